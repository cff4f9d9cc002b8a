# @package _global_
# Paper Table II: BiSH-PA with the parameter sets Pi1..Pi5 on the PSB (15 categories), 4-fold CV, fidelity mode.
#   bishtorch evaluate experiment=paper_table2                   # 5 jobs, 2 at a time (joblib)
#   bishtorch evaluate experiment=paper_table2 hydra/launcher=slurm   # the same sweep on a SLURM cluster
defaults:
  - override /data: psb15
  - override /protocol: cv4
  - override /hydra/launcher: joblib
experiment_name: paper_table2
table: II
threads: 1
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      params: pi1,pi2,pi3,pi4,pi5
  launcher:
    n_jobs: 2
