# A CPU-sized Table III run (the paper's recipe is trainer=default: 500 epochs, 2,048 points; ~900 h on a 2-core
# CPU for 10 x 4 folds x 2 tasks). Same optimiser, schedules (in epochs of the fitted set) and model selection;
# 15 epochs on 256 points take ~10 min per fold and task pair on one busy core.
#   bishtorch train data=psb15 trainer=quick repetitions=1 out_dir=outputs/paper_table3/psb15-pointnet-quick
defaults:
  - default
  - _self_
epochs: 15
num_points: 256
lr_decay_epochs: 5       # 3 decays in 15 epochs (default: every 20 of 500)
plot_every: 5
