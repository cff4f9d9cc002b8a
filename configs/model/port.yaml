# The popular PyTorch port's conventions (fxia22/pointnet.pytorch): T-Net default init + identity added,
# regulariser 0.001 x batch mean of the (unsquared) Frobenius norm, PyTorch BN epsilon and momentum 0.1.
defaults:
  - pointnet
  - _self_
variant: port
