# 24 views spread uniformly on the sphere (Table II, Pi4).
kind: fibonacci
num_views: 24
