# Table III's converged CPU protocol (PSB, 1 x 4 folds): the paper's optimiser and schedules (Adam lr 0.001,
# batch 32, TF staircase decays every 20 epochs of the fitted set), 256 points per training cloud, up to 200
# epochs with early stopping on the validation split (patience 25 epochs, more than one decay step) and the
# best-validation weights restored for the test; segmentation tested on every point of each test cloud.
#   bishtorch train data=psb15 trainer=cpu repetitions=1 out_dir=outputs/paper_table3/psb15-pointnet-cpu
defaults:
  - default
  - _self_
epochs: 200
num_points: 256
patience: 25
plot_every: 5
progress: false
