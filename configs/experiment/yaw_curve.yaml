# @package _global_
# Pose robustness (issue 17, beyond the paper): every test cloud turned about the vertical axis by 0-45 degrees in
# 5-degree steps (the bank unchanged; at 45 the views land on the bank's views again), PSB 15 categories, Pi1,
# 4-fold CV (fold seed 0). Add bish=... for another mode, e.g. the yaw search:
#   bishtorch evaluate experiment=yaw_curve
#   bishtorch evaluate experiment=yaw_curve "bish.yaw_search_deg=[0,15,30]" experiment_name=yaw_curve_search3
# Each job renders and cuts every object once (a shared store across the angles: scripts/selection.py yaw).
defaults:
  - override /data: psb15
  - override /params: pi1
  - override /protocol: cv4
  - override /hydra/launcher: joblib
experiment_name: yaw_curve
table: yaw
threads: 1
name: ${data.name}-${params.id}-${bish.mode}-${bish.fusion}-${bish.categorize}-yaw${protocol.yaw_deg}
protocol:
  yaw_deg: 0.0
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      protocol.yaw_deg: 0.0,5.0,10.0,15.0,20.0,25.0,30.0,35.0,40.0,45.0
  launcher:
    n_jobs: 2
