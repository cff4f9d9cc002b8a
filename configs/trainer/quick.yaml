# A CPU-sized Table III run (the paper's recipe is trainer=default: 500 epochs, 2,048 points; ~900 h on a 2-core
# CPU for 10 x 4 folds x 2 tasks). Same optimiser, schedules (in epochs of the fitted set) and model selection.
#   bishtorch train data=psb15 trainer=quick repetitions=1 out_dir=outputs/paper_table3/psb15-pointnet-quick
defaults:
  - default
  - _self_
epochs: 40
num_points: 512
lr_decay_epochs: 10      # 4 decays in 40 epochs (default: every 20 of 500)
plot_every: 10
