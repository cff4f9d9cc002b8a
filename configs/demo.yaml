# bishtorch demo: the main job on the embedded default (procedural objects, CPU, no download).
defaults:
  - data: procedural
  - views: grid40
  - render: default
  - bank: default
  - bish: default
  - _self_

holdout: null        # object name; null = the first object of the first category
out_dir: outputs/demo
device: cpu          # cpu | cuda | auto
