"""Slow, obvious twins of :mod:`bishtorch.scene.noise` kernels (pixel loops; tiny images only)."""

import torch
from torch import Tensor


def depth_edge_mask_naive(depth: Tensor, threshold: float, rel: float = 0.0, radius: int = 1,
                          holes: bool = True) -> Tensor:
    """Loop twin of :func:`bishtorch.scene.noise.depth_edge_mask` for one ``[H, W]`` image."""
    H, W = depth.shape
    z = depth.tolist()
    out = torch.zeros(H, W, dtype=torch.bool)
    for v in range(H):
        for u in range(W):
            zp = z[v][u]
            if zp <= 0:
                continue
            for vv in range(max(0, v - radius), min(H, v + radius + 1)):
                for uu in range(max(0, u - radius), min(W, u + radius + 1)):
                    zq = z[vv][uu]
                    if (holes and zq == 0) or (zq > 0 and abs(zq - zp) > threshold + rel * zp):
                        out[v, u] = True
    return out
