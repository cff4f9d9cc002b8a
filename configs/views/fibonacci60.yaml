# 60 views spread uniformly on the sphere (Table II, Pi5).
kind: fibonacci
num_views: 60
