# The paper's Table III recipe on one GPU: 500 epochs, 2,048 points, Adam lr 0.001, batch 32, AMP, model selection
# on 10 % of each training fold. Run it with workers=8: the 4 folds x 2 tasks train at once, each in a process of
# its own on the one GPU (a PointNet step at batch 32 is far too small to fill an H100 alone).
#   bishtorch train data=psb15 trainer=gpu_paper repetitions=1 workers=8 out_dir=outputs/paper_table3/psb15-pointnet-gpu
defaults:
  - default
  - _self_
device: cuda
amp: true
epochs: 500
num_points: 2048
checkpoint_every: 50     # a segmenter's checkpoint is ~100 MB: not every one of 500 short epochs
plot_every: 0
progress: false
