# 1/8 of the TF widths: for tests and smoke runs of the plumbing only (not a baseline).
defaults:
  - pointnet
  - _self_
width: 0.125
