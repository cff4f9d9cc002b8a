# Seconds-long smoke run (tests): 2 epochs, 256 points, CPU, no progress bars.
defaults:
  - default
  - _self_
epochs: 2
batch_size: 8
num_points: 256
eval_points: 256
eval_batch_size: 8
val_fraction: 0.1
device: cpu
progress: false
plot_every: 0             # plot only at the end
