# bishtorch train: PointNet / PointNet-TL over repeated k-fold cross-validation (paper Table III).
# Default data = the embedded procedural set (no download); Table III: data=psb (15 categories), 10 x 4 folds.
defaults:
  - data: procedural
  - model: pointnet
  - trainer: default
  - _self_

folds: 4             # k-fold cross-validation (paper: 4)
repetitions: 10      # repetitions with fold seeds seed .. seed+9 (paper: 10)
seed: 0
out_dir: outputs/train
workers: 1          # (fold, task) trainings at once, one process and one torch thread each (GPU: several share it)

transfer:            # PointNet-TL; source=none -> plain PointNet
  source: none       # none | modelnet40 | procedural | psb
  modelnet40_path: null    # folder of modelnet40_ply_hdf5_2048/ply_data_train*.h5 (needs h5py)
  per_category: 200        # procedural substitute: objects per category, seeds data.seed + seed_offset
  seed_offset: 10000
  categories: null         # procedural: null = all; psb: categories disjoint from data.categories
  psb_root: null
  epochs: 250              # pre-training epochs (TF ModelNet40 default)
  val_fraction: 0.05
  reinit: head             # head: copy the encoder only | none: copy every matching tensor
  packed: null             # procedural | psb: a packed-clouds file of the source instead of its meshes
