# PointNet as the original TF release (charlesq34/pointnet): zero-init T-Nets, TF widths, keep 0.7 / 0.8.
variant: faithful        # faithful | port (fxia22-style T-Net init and unsquared regulariser)
input_transform: true
feature_transform: true
reg_weight: 0.001        # x 1/2 sum_batch ||A A^T - I||^2 on the feature transform
dropout_cls: 0.3
dropout_seg: 0.2
batch_norm: true
width: 1.0
one_hot: true
layout: channels_last    # channels_last (fast) | channels_first (its twin: [B, C, N] as the TF graph); same results
