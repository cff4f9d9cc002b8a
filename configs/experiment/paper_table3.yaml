# @package _global_
# Paper Table III, BiSH-PA column: Pi1 on the PSB (15 categories), 4-fold CV repeated 10 times (fold seeds 0..9),
# averaged. Two jobs of 5 repetitions each (seeds 0-4 and 5-9) run side by side; the report pools their
# repetitions into one row.
#   bishtorch evaluate experiment=paper_table3
defaults:
  - override /data: psb15
  - override /params: pi1
  - override /protocol: cv4
  - override /hydra/launcher: joblib
experiment_name: paper_table3
table: III
threads: 1
name: ${data.name}-${params.id}-${bish.mode}-${bish.fusion}-${bish.categorize}-${data.orientation}-seeds${protocol.seed}+${protocol.repetitions}
protocol:
  repetitions: 5
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      protocol.seed: 0,5
  launcher:
    n_jobs: 2
