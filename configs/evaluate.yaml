# bishtorch evaluate: cross-validated BiSH-PA categorization and segmentation (paper section IV-A).
#   bishtorch evaluate                          # PSB, 15 categories, Pi1, fidelity, 4-fold CV, one repetition
#   bishtorch evaluate experiment=paper_table2  # Table II: Pi1..Pi5 (multirun)
#   bishtorch evaluate experiment=paper_table3  # Table III, BiSH-PA column: Pi1, 10 x 4-fold CV
# Run folders: ${out_root}/${experiment_name}/${name}; running the same command again resumes (finished folds
# are kept). The results feed `bishtorch report`.
defaults:
  - data: psb15
  - views: grid40
  - render: default
  - bank: default
  - bish: default
  - params: pi1
  - mode: fidelity
  - protocol: cv4
  - _self_
  - experiment: null     # last: an experiment file overrides the values above

experiment_name: evaluate
table: II
name: ${data.name}-${params.id}-${bish.mode}-${bish.fusion}-${bish.categorize}-${data.orientation}
out_root: outputs
device: cpu          # cpu | cuda | auto
threads: null        # CPU threads of torch and numba; null = default
progress: true

hydra:
  run:
    dir: ${out_root}/${experiment_name}/${name}
  sweep:
    dir: ${out_root}/${experiment_name}
    subdir: ${name}
  job:
    chdir: false
  output_subdir: null          # the run writes its own resolved config into run.json
