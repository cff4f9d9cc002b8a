# @package _global_
# Paper Table III, BiSH-PA column, on the SIMULATED RD-like dataset (configs/data/rd_sim.yaml; not the paper's real
# scans of RD): Pi1, 4-fold CV repeated 10 times (fold seeds 0..9), averaged. Two jobs of 5 repetitions each
# (seeds 0-4 and 5-9) run side by side; the report pools them into one row of Table III's rd_sim block.
#   bishtorch rd-build                      # once: writes outputs/rd_sim
#   bishtorch evaluate experiment=rd_table3
defaults:
  - override /data: rd_sim
  - override /params: pi1
  - override /protocol: cv4
  - override /hydra/launcher: joblib
experiment_name: rd_table3
table: III
threads: 1
name: ${data.name}-${params.id}-${bish.mode}-${bish.fusion}-${bish.categorize}-seeds${protocol.seed}+${protocol.repetitions}
protocol:
  repetitions: 5
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      protocol.seed: 0,5
  launcher:
    n_jobs: 2
