# Paper Table III: 4-fold cross-validation repeated 10 times (fold seeds 0..9), results averaged.
defaults:
  - cv4
  - _self_
repetitions: 10
