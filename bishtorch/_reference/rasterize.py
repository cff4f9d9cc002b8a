"""Slow, obvious twin of :func:`bishtorch.ops.rasterize.rasterize_surfels`.

Plain Python loops over clouds, views, points and sprite pixels with a per-pixel depth buffer. It
follows the definition written in :mod:`bishtorch.ops.rasterize` operation by operation, in the
input's floating dtype (numpy scalars), so that the batched kernel must match it exactly.
"""

import math

import numpy as np
import torch
from torch import Tensor

__all__ = ["rasterize_surfels_naive"]

_EMPTY = np.iinfo(np.int64).max


def _per_cloud(value, b: int, T) -> np.floating:
    if isinstance(value, Tensor):
        value = value.reshape(-1)[b if value.numel() > 1 else 0].item()
    return T(value)


def rasterize_surfels_naive(
    points: Tensor,
    normals: Tensor,
    radii: Tensor,
    lengths: Tensor,
    world_to_cam: Tensor,
    image_size: int,
    focal: float,
    near: float | Tensor = 0.1,
    far: float | Tensor = 5.0,
    oriented: bool = True,
    cull_backfaces: bool = False,
    normal_eps: float | Tensor = 0.01,
    max_radius_px: float = 64.0,
) -> Tensor:
    """Loop version of :func:`bishtorch.ops.rasterize.rasterize_surfels` (same arguments).

    Returns:
        ``[B, V, H, W]`` int64 index of the visible point, ``-1`` where empty.
    """
    T = np.float64 if points.dtype == torch.float64 else np.float32
    P = points.detach().cpu().numpy().astype(T)
    Nr = normals.detach().cpu().numpy().astype(T)
    Rd = radii.detach().cpu().numpy().astype(T)
    L = lengths.detach().cpu().numpy()
    M = world_to_cam.detach().cpu().numpy().astype(T)
    B, V = M.shape[:2]
    H = W = int(image_size)
    f, cx, cy = T(focal), T(W / 2), T(H / 2)
    max_r = T(max_radius_px)
    half, one, zero, cos2 = T(0.5), T(1.0), T(0.0), T(0.0025)
    # pixel-centre ray coordinates, computed in float64 then rounded (as the kernel does)
    a_col = [T(((j + 0.5) - W / 2) / focal) for j in range(W)]
    b_row = [T(((i + 0.5) - H / 2) / focal) for i in range(H)]
    out = np.full((B, V, H, W), -1, dtype=np.int64)
    for b in range(B):
        nr, fr, eps = _per_cloud(near, b, T), _per_cloud(far, b, T), _per_cloud(normal_eps, b, T)
        for v in range(V):
            m = M[b, v]
            zbuf = np.full((H, W), _EMPTY, dtype=np.int64)
            for i in range(int(L[b])):
                px, py, pz = P[b, i]
                qx, qy, qz = Nr[b, i]
                r = Rd[b, i]
                x = ((m[0, 0] * px + m[0, 1] * py) + m[0, 2] * pz) + m[0, 3]
                y = ((m[1, 0] * px + m[1, 1] * py) + m[1, 2] * pz) + m[1, 3]
                z = ((m[2, 0] * px + m[2, 1] * py) + m[2, 2] * pz) + m[2, 3]
                nx = (m[0, 0] * qx + m[0, 1] * qy) + m[0, 2] * qz
                ny = (m[1, 0] * qx + m[1, 1] * qy) + m[1, 2] * qz
                nz = (m[2, 0] * qx + m[2, 1] * qy) + m[2, 2] * qz
                s = (nx * x + ny * y) + nz * z
                if not r > zero or z < nr or z > fr:
                    continue
                if cull_backfaces:
                    if not -s > eps:
                        continue
                elif not abs(s) > eps:
                    continue
                u0 = (f * x) / z + cx
                v0 = (f * y) / z + cy
                h = min((f * r) / z, max_r)
                c_lo = max(math.ceil((u0 - h) - half), 0)
                c_hi = min(math.floor((u0 + h) - half), W - 1)
                r_lo = max(math.ceil((v0 - h) - half), 0)
                r_hi = min(math.floor((v0 + h) - half), H - 1)
                thr = r * r - ((x * x + y * y) + z * z)
                for row in range(r_lo, r_hi + 1):
                    bb = b_row[row]
                    for col in range(c_lo, c_hi + 1):
                        if oriented:
                            aa = a_col[col]
                            den = nx * aa + (ny * bb + nz)
                            with np.errstate(divide="ignore", invalid="ignore"):
                                t = s / den
                            dd = aa * aa + (bb * bb + one)
                            dp2 = (x + x) * aa + ((y + y) * bb + (z + z))
                            g = (t * dd - dp2) * t
                            if not (g <= thr and den * den >= cos2 * dd and t > zero):
                                continue
                            depth = t
                        else:
                            du = T(col + 0.5) - u0
                            dv = T(row + 0.5) - v0
                            if not du * du + dv * dv <= h * h:
                                continue
                            depth = z
                        bits = int(np.array(depth, dtype=np.float32).view(np.int32))
                        key = (bits << 32) | i
                        if key < zbuf[row, col]:
                            zbuf[row, col] = key
            hit = zbuf != _EMPTY
            out[b, v][hit] = zbuf[hit] & 0xFFFFFFFF
    return torch.from_numpy(out).to(points.device)
