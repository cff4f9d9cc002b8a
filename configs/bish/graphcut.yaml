# BiSH-PA with the paper's graph-cut fusion instead of the released kNN smoothing.
defaults:
  - default
  - _self_
fusion: graphcut
