# Labelled PSB as 3,000 area-weighted surface samples per model (the golden vectors' inputs).
name: psb19_sampled
defaults:
  - psb
  - _self_
surfels:
  method: sample
  num_points: 3000
  radius_rule: knn
