"""Synthetic inputs shared by the tests and the benchmarks (so that a benchmark runs from an installed package,
without ``tests/``): render-like silhouettes and a surfel blob (the physics check's cylinder is in
:mod:`bishtorch.testing.scenes.physics`)."""

import numpy as np
import torch

from bishtorch.structures import SurfelCloud

__all__ = ["ellipse", "blob_image", "blob_batch", "blob_cloud"]


def ellipse(H: int, W: int, cy: float, cx: float, ry: float, rx: float) -> np.ndarray:
    y, x = np.mgrid[:H, :W]
    return ((y - cy) / ry) ** 2 + ((x - cx) / rx) ** 2 <= 1.0


def blob_image(rng: np.random.Generator, H: int = 256, W: int = 256) -> np.ndarray:
    """A render-like silhouette: union of ellipses and bars, minus elliptic holes, sometimes two
    components stacked with a gap, sometimes ragged edges. Keeps a margin of ``H/16`` pixels."""
    m = np.zeros((H, W), dtype=bool)
    cy, cx = H / 2, W / 2
    for _ in range(rng.integers(1, 4)):
        m |= ellipse(H, W, cy + rng.uniform(-H / 6, H / 6), cx + rng.uniform(-W / 6, W / 6),
                     rng.uniform(H / 12, H / 3.5), rng.uniform(W / 12, W / 3.5))
    if rng.random() < 0.5:  # a bar (leg, handle)
        y0, x0 = int(rng.uniform(H / 8, H / 2)), int(rng.uniform(W / 8, 3 * W / 4))
        m[y0:y0 + int(rng.uniform(H / 8, H / 3)), x0:x0 + int(rng.uniform(2, W / 10))] = True
    for _ in range(rng.integers(0, 3)):  # holes
        m &= ~ellipse(H, W, cy + rng.uniform(-H / 8, H / 8), cx + rng.uniform(-W / 8, W / 8),
                      rng.uniform(2, H / 12), rng.uniform(2, W / 12))
    if rng.random() < 0.25:  # empty band: two components stacked
        y = int(rng.uniform(H / 3, 2 * H / 3))
        m[y:y + rng.integers(1, 6)] = False
    if rng.random() < 0.3:  # ragged boundary
        m ^= (rng.random((H, W)) < 0.02) & ellipse(H, W, cy, cx, H / 3, W / 3)
    g = H // 16
    m[:g], m[-g:], m[:, :g], m[:, -g:] = False, False, False, False
    return m


def blob_batch(n: int, H: int = 256, W: int = 256, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([blob_image(rng, H, W) for _ in range(n)])


def blob_cloud(n=3000, seed=0, semi_axes=(0.10, 0.07, 0.05), radius=0.01, noise=0.03, quantum=None,
               name="blob") -> SurfelCloud:
    """A noisy ellipsoid of surfels (metres): about 20 cm long, 1 cm disks, 3 part labels by x.

    Args:
        quantum: if set, coordinates are rounded to multiples of it (e.g. ``2**-10``), so that adding
            a dyadic translation is exact in float32.
    """
    g = torch.Generator().manual_seed(seed)
    d = torch.nn.functional.normalize(torch.randn(n, 3, generator=g, dtype=torch.float64), dim=-1)
    ax = torch.tensor(semi_axes, dtype=torch.float64)
    pts = d * ax * (1.0 + noise * torch.randn(n, 1, generator=g, dtype=torch.float64))
    nrm = torch.nn.functional.normalize(d / ax, dim=-1)
    if quantum is not None:
        pts = torch.round(pts / quantum) * quantum
    labels = torch.bucketize(pts[:, 0].contiguous(), torch.tensor([-0.03, 0.03], dtype=torch.float64))
    return SurfelCloud(name, "blob", pts.float(), nrm.float(), torch.full((n,), float(radius)), labels,
                       ("left", "middle", "right"))
