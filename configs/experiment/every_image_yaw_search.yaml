# @package _global_
# The named mode every_image_yaw_search (issue 17; configs/bish/every_image_yaw_search.yaml, chosen on fold seed 100:
# experiments/selection/) on the reported folds: PSB 15 categories, Pi1, 4-fold CV repeated 10 times (fold seeds
# 0..9, two jobs of 5 repetitions), Table III. Run once, after the selection; do not tune on its results.
#   bishtorch evaluate experiment=every_image_yaw_search
defaults:
  - override /data: psb15
  - override /params: pi1
  - override /bish: every_image_yaw_search
  - override /mode: clean
  - override /protocol: cv4
  - override /hydra/launcher: joblib
experiment_name: every_image_yaw_search
table: III
threads: 1
name: ${data.name}-${params.id}-${bish.mode}-every_image_yaw_search-seeds${protocol.seed}+${protocol.repetitions}
protocol:
  repetitions: 5
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      protocol.seed: 0,5
  launcher:
    n_jobs: 2
