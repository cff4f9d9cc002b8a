"""Batched multi-view surfel rasterizer: index images by splatting oriented disks (bish_spec.md 3.3-3.4).

Definition (the loop twin :func:`bishtorch._reference.rasterize.rasterize_surfels_naive` follows it
operation by operation, so both give identical images). All arithmetic is in the points' floating
dtype ``T``, in the order written; ``M = world_to_cam[b, v]`` (cast to ``T``), ``f = focal``,
``c_x = W / 2``, ``c_y = H / 2`` (``H = W = image_size``).

1. Camera coordinates: ``x = ((M00 px + M01 py) + M02 pz) + M03`` (same for ``y``, ``z``);
   ``n' = ((M00 nx + M01 ny) + M02 nz, ...)``; ``s = (n'x x + n'y y) + n'z z`` (= ``n . p_cam``).
2. A point is dropped if it is padding (index ``>= lengths[b]``), ``r <= 0``, ``z < near``, ``z > far``,
   or ``|s| <= normal_eps`` (with ``cull_backfaces``: ``-s <= normal_eps``). ``near > 0`` is required;
   ``near``, ``far`` and ``normal_eps`` are in world units (metres), as in the released code.
3. Sprite: ``u0 = (f x) / z + c_x``, ``v0 = (f y) / z + c_y``, half side ``h = min((f r) / z,
   max_radius_px)``. **Pixel convention**: pixel ``(row, col)`` has its centre at
   ``(u, v) = (col + 0.5, row + 0.5)`` (OpenGL window coordinates; ``c_x = W / 2`` is the image
   centre, between columns ``W/2 - 1`` and ``W/2``). The sprite covers the pixels whose centres lie in
   the square ``|u - u0| <= h, |v - v0| <= h``, computed as columns ``ceil((u0 - h) - 0.5) ..
   floor((u0 + h) - 0.5)`` (likewise rows), clipped to the image.
4. Fragment test at pixel ``(row, col)``, ray ``d = (a, b, 1)`` with ``a = T(((col + 0.5) - c_x) / f)``
   and ``b = T(((row + 0.5) - c_y) / f)`` (computed in float64, then rounded to ``T``):

   - ``oriented=True`` (true disk): ``den = n'x a + (n'y b + n'z)``, ``t = s / den`` (ray-plane
     intersection depth), ``dd = a a + (b b + 1)``, ``dp2 = (x + x) a + ((y + y) b + (z + z))``,
     ``g = (t dd - dp2) t`` (= ``|t d - p|^2 - |p|^2``); kept iff ``g <= r r - ((x x + y y) + z z)``
     (intersection within ``r`` of the centre), ``den den >= 0.0025 dd`` (``|cos| >= 0.05`` for unit
     normals) and ``t > 0``. Depth = ``t``.
   - ``oriented=False`` (screen-space disk): ``du = T(col + 0.5) - u0``, ``dv = T(row + 0.5) - v0``;
     kept iff ``du du + dv dv <= h h``. Depth = ``z``.
5. Z-buffer: the fragment with the smallest key ``(bits(float32(depth)) << 32) | point_index`` wins
   (``bits`` = the IEEE bit pattern as an int32, monotone for positive depths), i.e. nearest depth,
   ties to the smallest point index.

Backends: on CPU (float32 / float64) the default ``backend="auto"`` runs the numba kernel of
:mod:`bishtorch.ops._rasterize_cpu` (a loop over views, each with its own z-buffer, vectorized over
the pixels of sprite rows; see its docstring), elsewhere the torch implementation below. Both give the
images of the definition.

Torch implementation: per-point quantities for all ``B V N`` (point, view) pairs; visible pairs are
bucketed by sprite size (rows and columns separately; for oriented disks the sprite is first
tightened to the projected ellipse's bounding box plus a 1-pixel margin, which cannot change the
result). Each bucket is processed in ``[KH, KW, S]`` fragment chunks (surfels innermost, separable
per-row / per-column terms, preallocated workspaces, branch-free integer masks instead of boolean
ops) and the z-buffer is one ``scatter_reduce_(amin)`` per chunk into a ``[B V, H + 1, W + 1]``
int64 buffer whose extra row and column absorb the window padding. A rejected fragment's key is
exactly the empty value, so the index image is the buffer's low word. Surfels are drawn front layer
first, and later layers skip surfels that a max-pyramid of the z-buffer proves hidden
(``depth_passes``); both the tightening and this culling are exact. Tests:
``tests/ops/test_rasterize.py`` (exact equality with the loop twin, both backends).
"""

import functools
import importlib.util
import math
import sys
from concurrent.futures import ThreadPoolExecutor

import torch
from torch import Tensor

from bishtorch.checks import check_int_arg, check_same_device, check_tensor
from bishtorch.errors import InputError

__all__ = ["rasterize_surfels", "label_images", "silhouettes"]

_EMPTY = torch.iinfo(torch.int64).max
_EMPTY_HI = 0x7FFFFFFF  # high word of a rejected fragment (above +inf = 0x7F800000)
_LITTLE_ENDIAN = sys.byteorder == "little"


def _size_classes(max_size: int) -> list[int]:
    """Window sizes of the buckets: 1..8, then steps of 2 to 16, 4 to 32, 8 to 64, ..."""
    sizes, step, s = list(range(1, 9)), 2, 8
    while s < max_size:
        for _ in range(4):
            s += step
            sizes.append(s)
        step *= 2
    return [k for k in sizes if k < max_size] + [max_size]


def _per_cloud(value: float | Tensor, B: int, dtype, device) -> Tensor:
    """A float or ``[B]`` tensor -> ``[B, 1, 1]`` in ``dtype``."""
    t = torch.as_tensor(value, device=device).to(dtype)
    return t.reshape(-1).expand(B).reshape(B, 1, 1) if t.numel() == 1 else t.reshape(B, 1, 1)


def _ellipse_bbox(x, y, z, nx, ny, nz, s, r, f: float, cx: float, cy: float):
    """Pixel bounding box of an oriented disk's projection (float64), used to tighten sprites.

    The disk's projection is ``{d = (a, b, 1): d^T C d <= 0}`` with
    ``C = s^2 I - s (p n^T + n p^T) + (|p|^2 - r^2) n n^T`` (``s = n . p``).

    Returns:
        ``(u_lo, u_hi, v_lo, v_hi, ok)``, all ``[S]``; ``ok`` is False where the region is not a
        bounded non-empty ellipse (then the sprite square is kept).
    """
    p = [t.double() for t in (x, y, z)]
    n = [t.double() for t in (nx, ny, nz)]
    s, r = s.double(), r.double()
    k = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) - r * r
    s2 = s * s

    def c(i, j):
        return (s2 if i == j else 0.0) - s * (p[i] * n[j] + n[i] * p[j]) + k * n[i] * n[j]

    c00, c01, c11, c02, c12, c22 = c(0, 0), c(0, 1), c(1, 1), c(0, 2), c(1, 2), c(2, 2)
    det = c00 * c11 - c01 * c01
    ok = (c00 > 0) & (det > 0)
    det = torch.where(ok, det, 1.0)
    i00, i11, i01 = c11 / det, c00 / det, -c01 / det  # inverse of the 2x2 block
    ma = -(i00 * c02 + i01 * c12)  # ellipse centre (ray coordinates)
    mb = -(i01 * c02 + i11 * c12)
    kc = c22 + c02 * ma + c12 * mb  # value at the centre (< 0 for a non-empty ellipse)
    ok = ok & (kc < 0)
    ea = (-kc * i00).clamp_min(0).sqrt()
    eb = (-kc * i11).clamp_min(0).sqrt()
    return f * (ma - ea) + cx, f * (ma + ea) + cx, f * (mb - eb) + cy, f * (mb + eb) + cy, ok


def _take(table: Tensor, index: Tensor) -> Tensor:
    """``table[index]`` for a 1-D table (``index_select`` is much faster than advanced indexing)."""
    return table.index_select(0, index.reshape(-1)).view(index.shape)


class _Work:
    """Reusable flat workspaces (avoids page-faulting fresh allocations for every chunk)."""

    def __init__(self, n: int, dtype, device):
        self.f = [torch.empty(n, dtype=dtype, device=device) for _ in range(3)]
        self.pix = torch.empty(n, dtype=torch.int64, device=device)
        self.key = torch.empty(n, dtype=torch.int64, device=device)


def rasterize_surfels(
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
    max_fragments: int = 1 << 18,
    depth_passes: int = 2,
    occlusion_tile: int = 8,
    num_workers: int = 1,
    backend: str = "auto",
) -> Tensor:
    """Render index images of padded surfel clouds from many views at once.

    Args:
        points: ``[B, N, 3]`` surfel centres (world frame), zero padded.
        normals: ``[B, N, 3]`` unit normals (sign arbitrary).
        radii: ``[B, N]`` disk radii (world units).
        lengths: ``[B]`` number of valid points per cloud; points ``>= lengths[b]`` never render.
        world_to_cam: ``[B, V, 4, 4]`` rigid world-to-camera transforms (camera looks along ``+z``).
        image_size: ``W = H`` in pixels; principal point ``(W / 2, H / 2)``.
        focal: focal length ``f`` in pixels.
        near, far: depth range of the surfel centres (float or ``[B]``), ``0 < near``, ``far < 1e19``.
        oriented: true oriented disks (ray-plane test) or screen-space disks of radius ``f r / z``.
        cull_backfaces: drop surfels whose normal points away from the camera (``n . p_cam >= -eps``).
        normal_eps: grazing threshold on ``|n . p_cam|`` (float or ``[B]``, world units).
        max_radius_px: clamp of the sprite half side (like a GPU's maximum point size).
        max_fragments: fragments per chunk (memory / cache trade-off; does not change the result).
        depth_passes: surfels are drawn in this many depth layers per view, front first; from the
            second layer on, a surfel is skipped when every ``occlusion_tile``-square tile under its
            sprite is already covered by fragments strictly nearer than its nearest possible fragment
            (exact: it could not win any pixel). 1 disables the culling.
        occlusion_tile: tile side of that test, in pixels (a power of two).
        num_workers: CPU only: Python threads drawing disjoint blocks of views in parallel (the
            z-buffer scatter is single-threaded in PyTorch). With more than one, torch's intra-op
            thread count is set to 1 for the duration of the call (a process-wide setting), then
            restored. Does not change the result.
        backend: ``"torch"`` (the bucketed implementation described above; the one for CUDA),
            ``"numba"`` (the CPU kernel :mod:`bishtorch.ops._rasterize_cpu`: float32 / float64 only,
            inputs are copied to the CPU and the result back to their device; ``max_fragments``,
            ``depth_passes``, ``occlusion_tile`` and ``num_workers`` do not apply; it renders the views
            on ``torch.get_num_threads()`` threads) or
            ``"auto"``: numba for float32 / float64 CPU tensors (when numba is installed), else torch.
            All give the same images.

    Returns:
        ``[B, V, H, W]`` int64 index of the visible point in ``0..N-1``, ``-1`` where empty.

    Example:
        >>> pts = torch.tensor([[[0.0, 0.0, 1.0]]]); nrm = torch.tensor([[[0.0, 0.0, 1.0]]])
        >>> w2c = torch.eye(4).expand(1, 2, 4, 4)
        >>> idx = rasterize_surfels(pts, nrm, torch.tensor([[0.05]]), torch.tensor([1]), w2c, 32, 32.0)
        >>> idx.shape, int((idx[0, 0] == 0).sum())
        (torch.Size([1, 2, 32, 32]), 12)
    """
    dims: dict = {}
    check_tensor("points", points, ("B", "N", 3), "float", True, dims)
    check_tensor("normals", normals, ("B", "N", 3), "float", True, dims)
    check_tensor("radii", radii, ("B", "N"), "float", True, dims, low=0)
    check_tensor("lengths", lengths, ("B",), "int", dims=dims, low=0, high=dims["N"])
    check_tensor("world_to_cam", world_to_cam, ("B", "V", 4, 4), "float", True, dims)
    check_same_device(dict(points=points, normals=normals, radii=radii, lengths=lengths, world_to_cam=world_to_cam))
    check_int_arg("image_size", image_size, 1)
    if not (isinstance(focal, int | float) and math.isfinite(focal) and focal > 0):
        raise InputError(f"focal: expected a finite number > 0, got {focal!r}")
    B, N, _ = points.shape
    V = world_to_cam.shape[1]
    H = W = int(image_size)
    T, dev = points.dtype, points.device
    if backend not in ("auto", "torch", "numba"):
        raise InputError(f"unknown backend {backend!r} (expected 'auto', 'torch' or 'numba')")
    numba_ok = T in (torch.float32, torch.float64)
    if backend == "numba" and not numba_ok:
        raise TypeError(f"the numba backend needs float32 or float64 points, not {T}")
    if backend == "numba" or (backend == "auto" and numba_ok and dev.type == "cpu" and _have_numba()):
        return _rasterize_numba(points, normals, radii, lengths, world_to_cam, W, focal, near, far, oriented,
                                cull_backfaces, normal_eps, max_radius_px)
    BV, W1 = B * V, W + 1
    HW1 = (H + 1) * W1

    def empty():
        return torch.full((B, V, H, W), -1, dtype=torch.int64, device=dev)

    # ---- 1-2. camera coordinates and per-point visibility, [B, V, N] ----
    M = world_to_cam.to(device=dev, dtype=T)
    m = [[M[:, :, i, j, None] for j in range(4)] for i in range(3)]  # [B, V, 1]
    P = [points[:, None, :, k] for k in range(3)]  # [B, 1, N]
    Q = [normals[:, None, :, k].to(T) for k in range(3)]
    x, y, z = (((m[i][0] * P[0] + m[i][1] * P[1]) + m[i][2] * P[2]) + m[i][3] for i in range(3))
    nx, ny, nz = ((m[i][0] * Q[0] + m[i][1] * Q[1]) + m[i][2] * Q[2] for i in range(3))
    s = (nx * x + ny * y) + nz * z  # [B, V, N]
    rad = radii.to(T)[:, None, :].expand(B, V, N)
    nr, fr = _per_cloud(near, B, T, dev), _per_cloud(far, B, T, dev)
    eps = _per_cloud(normal_eps, B, T, dev)
    valid = (torch.arange(N, device=dev)[None, None, :] < lengths.to(dev)[:, None, None]) & (rad > 0)
    valid = valid & (z >= nr) & (z <= fr) & ((-s > eps) if cull_backfaces else (s.abs() > eps))
    sel = valid.reshape(-1).nonzero().squeeze(1)  # [S] flat (b, v, i)
    if sel.numel() == 0:
        return empty()
    x, y, z, nx, ny, nz, s, rad = (t.reshape(-1).index_select(0, sel) for t in (x, y, z, nx, ny, nz, s, rad))
    bv, pid = sel // N, (sel % N).to(torch.int32)

    # ---- 3. sprites, [S] ----
    f, cx, cy = float(focal), W / 2, H / 2
    u0 = (f * x) / z + cx
    v0 = (f * y) / z + cy
    h = torch.clamp_max((f * rad) / z, max_radius_px)
    c_lo = torch.ceil(((u0 - h) - 0.5).clamp(-1, W)).long().clamp_min(0)
    c_hi = torch.floor(((u0 + h) - 0.5).clamp(-1, W)).long().clamp_max(W - 1)
    r_lo = torch.ceil(((v0 - h) - 0.5).clamp(-1, H)).long().clamp_min(0)
    r_hi = torch.floor(((v0 + h) - 0.5).clamp(-1, H)).long().clamp_max(H - 1)
    careful = torch.zeros_like(c_lo, dtype=torch.bool)
    zd, rd = z.double(), rad.double()
    if oriented:
        # tighten to the projected ellipse (+1 px margin, float64: does not change the result)
        ul, uh, vl, vh, ok = _ellipse_bbox(x, y, z, nx, ny, nz, s, rad, f, cx, cy)
        big = float(4 * (W + H))
        nok = ~ok
        c_lo = torch.maximum(c_lo, torch.ceil((ul - 1.5).masked_fill_(nok, -big).clamp(-big, big)).long())
        c_hi = torch.minimum(c_hi, torch.floor((uh + 0.5).masked_fill_(nok, big).clamp(-big, big)).long())
        r_lo = torch.maximum(r_lo, torch.ceil((vl - 1.5).masked_fill_(nok, -big).clamp(-big, big)).long())
        r_hi = torch.minimum(r_hi, torch.floor((vh + 0.5).masked_fill_(nok, big).clamp(-big, big)).long())
        # the fast path skips two tests that cannot fail: |cos| >= 0.05 over the whole sprite (bound
        # on the angle between sprite rays and the centre ray), and t > 0 (implied by the disk test
        # when r < z / 2); tiny disks (r^2 < 1e-5 |p|^2, cancellation-prone) also go the careful way.
        xd, yd = x.double(), y.double()
        pp = xd * xd + yd * yd + zd * zd
        nn = (nx.double() ** 2 + ny.double() ** 2 + nz.double() ** 2).sqrt()
        spread = (h.double() + 1.0) * 1.4143 / f
        cos_lb = s.double().abs() / pp.sqrt() - nn * spread
        careful = (cos_lb < 0.0505 + 1e-6) | (rd >= 0.5 * zd) | (rd * rd < 1e-5 * pp)
    keep = (c_lo <= c_hi) & (r_lo <= r_hi)
    kw, kh = c_hi - c_lo + 1, r_hi - r_lo + 1
    fast_dtype = T == torch.float32 and _LITTLE_ENDIAN

    # lower bound of a surfel's fragment depths (for the occlusion test), float32 bits
    if oriented:
        lb = (zd - 1.05 * rd - 1e-5 * zd).float()
        lb_ok = (lb > 0) & ~careful
    else:
        lb = z.float()
        lb_ok = torch.ones_like(keep)
    lb_bits = lb.view(torch.int32)

    # depth layer of each surfel within its view
    passes = max(1, int(depth_passes))
    if passes > 1:
        zmin = torch.full((BV,), float("inf"), dtype=torch.float64, device=dev).scatter_reduce(
            0, bv, zd, "amin")
        zmax = torch.full((BV,), -float("inf"), dtype=torch.float64, device=dev).scatter_reduce(
            0, bv, zd, "amax")
        zlo, zhi = zmin.index_select(0, bv), zmax.index_select(0, bv)
        zrel = (zd - zlo) / (zhi - zlo + 1e-12)
        layer = (zrel * passes).long().clamp(0, passes - 1)
    else:
        layer = torch.zeros_like(bv)

    # ---- 4. sort by (layer, bucket, careful, view, sprite corner) ----
    sizes = _size_classes(int(2 * max_radius_px) + 2)
    nc = len(sizes)
    # size class of every window size 0..max, as a lookup table (much faster than bucketize)
    cls_tab = torch.bucketize(torch.arange(sizes[-1] + 1), torch.tensor(sizes)).to(dev)
    kh, kw = kh.clamp(0, sizes[-1]), kw.clamp(0, sizes[-1])
    group = (_take(cls_tab, kh) * nc + _take(cls_tab, kw)) * 2 + careful.long()
    group = group + layer * (2 * nc * nc)
    # worker threads (CPU) own disjoint blocks of views, hence disjoint parts of the z-buffer
    nw = max(1, min(int(num_workers), BV)) if dev.type == "cpu" else 1
    worker = bv * nw // BV
    sort_key = (((worker * passes * 2 * nc * nc + group) * BV + bv) * HW1 + r_lo * W1) + c_lo
    sort_key = torch.where(keep, sort_key, torch.iinfo(torch.int64).max)
    order = torch.argsort(sort_key)
    order = order[: int(keep.sum())]
    if order.numel() == 0:
        return empty()

    def srt(t):
        return t.index_select(0, order)

    x, y, z, nx, ny, nz, s, rad, h, u0, v0 = map(srt, (x, y, z, nx, ny, nz, s, rad, h, u0, v0))
    c_lo, c_hi, r_lo, r_hi, bv, pid, group = map(srt, (c_lo, c_hi, r_lo, r_hi, bv, pid, group))
    lb_bits, lb_ok, layer, worker = srt(lb_bits), srt(lb_ok), srt(layer), srt(worker)
    thr = rad * rad - ((x * x + y * y) + z * z)
    x2, y2, z2 = x + x, y + y, z + z
    h2 = h * h
    zbits = z.to(torch.float32).view(torch.int32)
    base = bv * HW1
    if oriented:
        fields = dict(nx=nx, ny=ny, nz=nz, s=s, x2=x2, y2=y2, z2=z2, thr=thr)
    else:
        fields = dict(u0=u0, v0=v0, h2=h2, zbits=zbits)
    fields.update(r_lo=r_lo, r_hi=r_hi, c_lo=c_lo, c_hi=c_hi, base=base, pid=pid, group=group)
    # pixel tables with one extra entry for the window padding (any finite value)
    tabs = dict(
        a=(((torch.arange(W + 1, device=dev, dtype=torch.float64) + 0.5) - cx) / f).to(T),
        b=(((torch.arange(H + 1, device=dev, dtype=torch.float64) + 0.5) - cy) / f).to(T),
        uc=torch.arange(W + 1, device=dev).to(T) + 0.5,
        vc=torch.arange(H + 1, device=dev).to(T) + 0.5,
    )
    buf = torch.full((BV * HW1,), _EMPTY, dtype=torch.int64, device=dev)
    tile = 1 << max(0, int(occlusion_tile).bit_length() - 1)  # a power of two
    ctx = dict(buf=buf, fields=fields, tabs=tabs, sizes=sizes, nc=nc, passes=passes, tile=tile,
               H=H, W=W, BV=BV, oriented=oriented, fast=fast_dtype, max_fragments=max_fragments,
               bv=bv, r_lo=r_lo, r_hi=r_hi, c_lo=c_lo, c_hi=c_hi, lb_bits=lb_bits, lb_ok=lb_ok)
    counts = torch.bincount(worker * passes + layer, minlength=nw * passes).view(nw, passes)
    ends = counts.sum(1).cumsum(0).tolist()
    jobs = [(w, ends[w] - int(counts[w].sum()), counts[w].tolist()) for w in range(nw)]
    if nw == 1:
        _draw_worker(ctx, *jobs[0], v_lo=0, v_hi=BV)
    else:
        prev = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with ThreadPoolExecutor(nw) as pool:
                futs = [pool.submit(_draw_worker, ctx, *job, v_lo=-(-job[0] * BV // nw),
                                    v_hi=-(-(job[0] + 1) * BV // nw)) for job in jobs]
                for fut in futs:
                    fut.result()
        finally:
            torch.set_num_threads(prev)

    # empty pixels hold _EMPTY, whose low word is -1 as an int32: the low word is the answer
    low = buf.view(torch.int32).view(BV, H + 1, W1, 2)[:, :H, :W, 0 if _LITTLE_ENDIAN else 1]
    return low.to(torch.int64).reshape(B, V, H, W)


@functools.cache
def _have_numba() -> bool:
    return importlib.util.find_spec("numba") is not None


def _rasterize_numba(points, normals, radii, lengths, world_to_cam, W, focal, near, far, oriented, cull_backfaces,
                     normal_eps, max_radius_px) -> Tensor:
    """``backend="numba"``: the CPU kernel of :mod:`bishtorch.ops._rasterize_cpu` (same images)."""
    from bishtorch.ops import _rasterize_cpu

    B, N, _ = points.shape
    V = world_to_cam.shape[1]
    T, cpu = points.dtype, torch.device("cpu")

    def arr(t, dtype):
        return t.detach().to(device=cpu, dtype=dtype).contiguous().numpy()

    lengths_np = arr(lengths.reshape(B), torch.int64).clip(0, N)
    per_cloud = [arr(_per_cloud(v, B, T, cpu).reshape(B), T) for v in (near, far, normal_eps)]
    out = torch.empty((B, V, W, W), dtype=torch.int64)
    _rasterize_cpu.rasterize_views(arr(points, T), arr(normals, T), arr(radii, T), lengths_np,
                                   arr(world_to_cam, T), W, float(focal), *per_cloud, oriented=oriented,
                                   cull_backfaces=cull_backfaces, max_radius_px=float(max_radius_px),
                                   out=out.numpy(), num_threads=torch.get_num_threads())
    return out.to(points.device)


def _draw_worker(ctx: dict, w: int, start: int, layer_counts: list[int], v_lo: int, v_hi: int) -> None:
    """Draw the surfels ``start ..`` of one worker (views ``v_lo .. v_hi - 1``), layer by layer."""
    buf, fields, sizes, nc = ctx["buf"], ctx["fields"], ctx["sizes"], ctx["nc"]
    H, W, dev = ctx["H"], ctx["W"], buf.device
    ws = _Work(ctx["max_fragments"], ctx["tabs"]["a"].dtype, dev)
    HW1 = (H + 1) * (W + 1)
    own = buf[v_lo * HW1:v_hi * HW1]  # this worker's part of the z-buffer
    for li, cnt in enumerate(layer_counts):
        idx = torch.arange(start, start + cnt, device=dev)
        start += cnt
        if li > 0 and idx.numel() > 0:
            hidden = _occluded(own, idx, ctx["bv"] - v_lo, ctx["r_lo"], ctx["r_hi"], ctx["c_lo"], ctx["c_hi"],
                               ctx["lb_bits"], ctx["lb_ok"], v_hi - v_lo, H, W, ctx["tile"])
            idx = idx[~hidden]
        if idx.numel() == 0:
            continue
        L = {name: t.index_select(0, idx) for name, t in fields.items()}  # this layer, contiguous
        gid, counts = torch.unique_consecutive(L["group"], return_counts=True)
        pos = 0
        for g, n in zip(gid.tolist(), counts.tolist(), strict=True):
            g = g % (2 * nc * nc)
            KH, KW = sizes[(g >> 1) // nc], sizes[(g >> 1) % nc]
            bk = {name: t[pos:pos + n] for name, t in L.items()}
            pos += n
            _draw_bucket(buf, ws, bk, ctx["tabs"], KH, KW, H, W, ctx["oriented"],
                         bool(g & 1) or not ctx["fast"], ctx["max_fragments"])


def _draw_bucket(buf, ws, bk, tabs, KH, KW, H, W, oriented, careful, max_fragments) -> None:
    """Splat one bucket of surfels (all with windows of ``KH x KW`` pixels) into the z-buffer.

    Per-row (``[KH, S]``) and per-column (``[KW, S]``) terms are computed once per bucket; fragments
    are ``[KH, KW, S]`` chunks (surfels innermost, so every broadcast runs along a long axis).
    """
    dev = buf.device
    W1 = W + 1
    rows = bk["r_lo"] + torch.arange(KH, device=dev)[:, None]  # [KH, S]
    cols = bk["c_lo"] + torch.arange(KW, device=dev)[:, None]  # [KW, S]
    rows = torch.where(rows <= bk["r_hi"], rows, H)  # window padding -> the extra row
    cols = torch.where(cols <= bk["c_hi"], cols, W)  # window padding -> the extra column
    rowbase = bk["base"] + rows * W1  # [KH, S]
    if oriented:
        a, b = _take(tabs["a"], cols), _take(tabs["b"], rows)  # [KW, S], [KH, S]
        nxa = bk["nx"] * a
        nybz = bk["ny"] * b + bk["nz"]
        a2, b2p1 = a * a, b * b + 1.0
        xa2 = bk["x2"] * a
        ybz2 = bk["y2"] * b + bk["z2"]
    else:
        du = _take(tabs["uc"], cols) - bk["u0"]  # [KW, S]
        dv = _take(tabs["vc"], rows) - bk["v0"]  # [KH, S]
        du2, dv2 = du * du, dv * dv
    pid = bk["pid"]
    S = pid.numel()
    step = max(1, max_fragments // (KH * KW))
    for c0 in range(0, S, step):
        c = slice(c0, min(c0 + step, S))
        Sc = c.stop - c.start
        n = KH * KW * Sc
        shape = (KH, KW, Sc)
        pix = torch.add(rowbase[:, None, c], cols[None, :, c], out=ws.pix[:n].view(shape))
        if oriented:
            den = torch.add(nybz[:, None, c], nxa[None, :, c], out=ws.f[0][:n].view(shape))  # n . d
            t = torch.div(bk["s"][c], den, out=ws.f[1][:n].view(shape))  # ray-plane depth
            dd = torch.add(a2[None, :, c], b2p1[:, None, c], out=ws.f[2][:n].view(shape))  # |d|^2
            if careful:
                dp2 = xa2[None, :, c] + ybz2[:, None, c]
                g = (t * dd - dp2) * t
                ok = (g <= bk["thr"][c]) & (den * den >= dd * 0.0025) & (t > 0)
                depth_bits, rej = t.to(torch.float32).view(torch.int32), ok.to(torch.int32) - 1
            else:
                dd.mul_(t)
                m = torch.add(xa2[None, :, c], ybz2[:, None, c], out=den)  # dp2 (den is done)
                m.sub_(dd).mul_(t).add_(bk["thr"][c])  # (dp2 - t dd) t + thr = thr - g, >= 0 iff kept
                depth_bits, rej = t.view(torch.int32), m.view(torch.int32).bitwise_right_shift_(31)
        else:
            e = torch.add(du2[None, :, c], dv2[:, None, c], out=ws.f[0][:n].view(shape))
            depth_bits = bk["zbits"][c]
            if careful:
                rej = (e <= bk["h2"][c]).to(torch.int32) - 1
            else:
                m = torch.sub(bk["h2"][c], e, out=e)  # >= 0 iff kept
                rej = m.view(torch.int32).bitwise_right_shift_(31)
        # rej is 0 (kept) or -1 (rejected). key = (depth bits << 32) | point id for a kept fragment and
        # exactly _EMPTY (both words all ones but the sign bit) for a rejected one.
        if _LITTLE_ENDIAN:
            key = ws.key[:n]
            k32 = key.view(torch.int32).view(KH, KW, Sc, 2)
            torch.bitwise_or(pid[c], rej, out=k32[..., 0])
            torch.maximum(depth_bits, rej.bitwise_and_(_EMPTY_HI), out=k32[..., 1])
        else:
            hi = torch.maximum(depth_bits, rej & _EMPTY_HI).long()
            key = ((hi << 32) | (pid[c] | rej).long().bitwise_and_(0xFFFFFFFF)).reshape(-1)
        buf.scatter_reduce_(0, pix.view(-1), key, "amin")


def _occluded(buf, idx, bv, r_lo, r_hi, c_lo, c_hi, lb_bits, lb_ok, BV, H, W, tile) -> Tensor:
    """True for surfels ``idx`` hidden everywhere under their sprite (see ``depth_passes``).

    A max-pyramid of the z-buffer's depth words (tiles of ``tile * 2^l`` pixels) is built; each surfel
    uses the finest level at which its sprite spans at most 2 x 2 tiles, and is hidden when the
    largest depth word of those tiles is strictly below its lower depth bound.
    """
    W1 = W + 1
    hi_word = buf.view(torch.int32).view(BV, H + 1, W1, 2)[:, :H, :W, 1 if _LITTLE_ENDIAN else 0]
    Ht, Wt = -(-H // tile), -(-W // tile)
    if Ht * tile == H and Wt * tile == W:
        padded = hi_word
    else:
        padded = torch.full((BV, Ht * tile, Wt * tile), _EMPTY_HI, dtype=torch.int32, device=buf.device)
        padded[:, :H, :W] = hi_word
    levels = [padded.reshape(BV, Ht, tile, Wt, tile).amax((2, 4))]  # [BV, Ht, Wt]
    while max(levels[-1].shape[1:]) > 1 and len(levels) < 8:
        lv = levels[-1]
        h2, w2 = -(-lv.shape[1] // 2), -(-lv.shape[2] // 2)
        if lv.shape[1] != 2 * h2 or lv.shape[2] != 2 * w2:
            lv = torch.nn.functional.pad(lv, (0, 2 * w2 - lv.shape[2], 0, 2 * h2 - lv.shape[1]),
                                         value=_EMPTY_HI)
        levels.append(lv.reshape(BV, h2, 2, w2, 2).amax((2, 4)))
    r0, r1, c0, c1, b = (t.index_select(0, idx) for t in (r_lo, r_hi, c_lo, c_hi, bv))
    worst = torch.full_like(r0, _EMPTY_HI, dtype=torch.int32)
    todo = torch.ones_like(r0, dtype=torch.bool)
    shift0 = int(tile).bit_length() - 1  # tile is a power of two
    for li, lv in enumerate(levels):
        sh = shift0 + li
        tr0, tr1, tc0, tc1 = r0 >> sh, r1 >> sh, c0 >> sh, c1 >> sh
        here = todo & (tr1 - tr0 <= 1) & (tc1 - tc0 <= 1)
        if bool(here.any()):
            hl, wl = lv.shape[1], lv.shape[2]
            flat = lv.reshape(-1)
            tb = b * (hl * wl)
            m = torch.maximum(
                torch.maximum(_take(flat, tb + tr0 * wl + tc0), _take(flat, tb + tr0 * wl + tc1)),
                torch.maximum(_take(flat, tb + tr1 * wl + tc0), _take(flat, tb + tr1 * wl + tc1)),
            )
            worst = torch.where(here, m, worst)
            todo = todo & ~here
    return lb_ok.index_select(0, idx) & (worst < lb_bits.index_select(0, idx))


def label_images(index: Tensor, labels: Tensor) -> Tensor:
    """Label image of each view: ``labels[b, index]``, ``-1`` for background.

    Args:
        index: ``[B, V, H, W]`` int64 point index images (``-1`` empty).
        labels: ``[B, N]`` int64 point labels.

    Returns:
        ``[B, V, H, W]`` int64 labels, ``-1`` where ``index < 0``.
    """
    dims: dict = {}
    check_tensor("labels", labels, ("B", "N"), "int", dims=dims)
    check_tensor("index", index, ("B", *torch.as_tensor(index).shape[1:]), "int", dims=dims, low=-1,
                 high=dims["N"] - 1)
    B = index.shape[0]
    flat = index.reshape(B, -1)
    lab = labels.gather(1, flat.clamp_min(0))
    return torch.where(flat >= 0, lab, -1).reshape(index.shape)


def silhouettes(index: Tensor) -> Tensor:
    """Binary silhouettes ``index >= 0`` (``[*, H, W]`` bool)."""
    return index >= 0
