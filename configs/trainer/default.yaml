# Paper Table III protocol on the TF recipe: 500 epochs, Adam lr 0.001, batch 32, 2048 points.
task: both               # cls | seg | both (a classifier and a segmenter per fold)
epochs: 500
batch_size: 32           # global batch (split among torchrun ranks)
lr: 0.001
lr_decay_rate: null      # null = TF: 0.7 (cls), 0.5 (seg), staircase
lr_decay_epochs: 20      # decay step in epochs of the fitted set
lr_decay_step_samples: null   # TF absolute step (200000 cls); overrides lr_decay_epochs
lr_min: 1.0e-05
bn_momentum_init: 0.5    # TF bn_decay 0.5 -> 0.99, i.e. momentum 0.5 -> 0.01
bn_momentum_rate: 0.5
bn_momentum_min: 0.01
bn_decay_epochs: null    # null = TF: 20 (cls), 40 (seg)
weight_decay: 0.0
num_points: 2048
augment: tf              # tf: cls rotate about z (up) + jitter, seg none | none | rotate_jitter
jitter_sigma: 0.01
jitter_clip: 0.05
seg_weight: 1.0          # TF: auxiliary classifier weight 0
val_fraction: 0.1        # held out of the training folds for model selection
seed: 0
device: auto             # auto | cpu | cuda
amp: true                # CUDA only
checkpoint_dir: null     # set per fold by the entry point
eval_points: null        # seg test: null = every point of the cloud
eval_batch_size: 32
num_workers: 0
progress: true
plot: true
plot_every: 10
sync_bn: true
patience: null           # early stopping: epochs without a better validation score (null: run every epoch)
checkpoint_every: 1      # last.pt every this many epochs (and at the last one)
