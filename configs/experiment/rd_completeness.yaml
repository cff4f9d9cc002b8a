# @package _global_
# Segmentation accuracy vs scan completeness on the SIMULATED RD-like dataset (not the paper's real scans; the
# paper's Fig. 10-12 setting): the bank is built from the training objects' full (100 %) clouds, each test object
# is its cloud fused from the first 25 / 50 / 75 / 100 % of the scan path, with or without the viewpoint-aware
# filter (that level's scan poses, that scene's fused map). Pi1, 4-fold CV repeated 10 times; 8 jobs, 2 at a time.
#   bishtorch evaluate experiment=rd_completeness
defaults:
  - override /data: rd_sim
  - override /params: pi1
  - override /protocol: cv4x10
  - override /hydra/launcher: joblib
experiment_name: rd_completeness
table: completeness
threads: 1
name: ${data.name}-${params.id}-${bish.mode}-scan${protocol.test_fraction}-filter_${protocol.view_filter}
data:
  rd_fraction: 1.0        # the bank's clouds: the full scans
protocol:
  test_fraction: 1.0
  view_filter: false
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      protocol.test_fraction: 0.25,0.5,0.75,1.0
      protocol.view_filter: false,true
  launcher:
    n_jobs: 2
