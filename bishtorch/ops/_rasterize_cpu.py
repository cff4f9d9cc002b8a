"""Numba CPU kernel of :func:`bishtorch.ops.rasterize.rasterize_surfels` (``backend="numba"``).

It computes the images of the definition in :mod:`bishtorch.ops.rasterize` exactly: every quantity
of steps 1-4 is evaluated in the points' dtype ``T`` (float32 or float64) with the operations in the
written order. Constants enter as ``T`` values (the ``consts`` array), never as Python floats (which
would promote float32 arithmetic to float64), and the kernel is compiled without ``fastmath``, so
LLVM neither reassociates nor contracts to FMA (vectorizing the independent per-point and per-pixel
evaluations does not change their values). ``error_model="numpy"``: ``s / 0`` gives ``inf`` / ``nan``
like NumPy and torch instead of raising. Tests: ``tests/ops/test_rasterize.py`` (exact equality with
the loop twin and with the torch path).

Structure: a loop over the ``B V`` views (Python threads share them out; the kernel releases the GIL).
Each view owns its z-buffer, a float32 depth and an int32 point index per pixel, so there are no races:

1. :func:`_setup_view`: steps 1-3 for every point (a branch-free loop that LLVM vectorizes), with the
   sprites of oriented disks tightened to the projected ellipse's bounding box plus a 1-pixel margin
   (float64, the same formulas as the torch path's ``_ellipse_bbox``; this cannot change the result).
2. The visible surfels are drawn in index order. Each sprite row is cut into blocks of ``_LANES``
   pixels (a fixed trip count that LLVM vectorizes; the z-buffer rows and the column tables are padded
   and the lanes past the row's end are masked), with the full test of step 4 at every pixel.
3. The z-buffer comparison is the key order of step 5: for depths ``d >= 0`` (a kept fragment has
   ``t > 0``; screen-space depths are ``z >= near > 0``) ``bits(float32(d))`` is monotone, so ``key <
   key'`` iff ``d < d'``, or ``d == d'`` and ``i < i'``. An empty pixel holds ``(+inf, 2^31 - 1)``, which
   every fragment beats, as every key beats ``INT64_MAX``. The result does not depend on the order in
   which surfels are drawn.

Drawing front to back with an exact early depth test (skipping sprite blocks whose z-buffer depths
are all below a rigorous lower bound of the surfel's fragment depths) was tried and measured slower
than drawing every block: the vectorized block is cheap and the skip branch is unpredictable.
"""

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

__all__ = ["rasterize_views"]

_NO_POINT = np.int32(2**31 - 1)
_LANES = 16  # pixels per vectorized block of a sprite row


@njit(cache=True, error_model="numpy", nogil=True, inline="always")
def _ellipse_bbox(x, y, z, nx, ny, nz, s, r, f, cx, cy):
    """Float64 twin of :func:`bishtorch.ops.rasterize._ellipse_bbox` for one surfel (same formulas)."""
    k = (x * x + y * y + z * z) - r * r
    s2 = s * s
    c00 = (s2 - s * (x * nx + nx * x)) + k * nx * nx
    c11 = (s2 - s * (y * ny + ny * y)) + k * ny * ny
    c01 = (0.0 - s * (x * ny + nx * y)) + k * nx * ny
    c02 = (0.0 - s * (x * nz + nx * z)) + k * nx * nz
    c12 = (0.0 - s * (y * nz + ny * z)) + k * ny * nz
    c22 = (s2 - s * (z * nz + nz * z)) + k * nz * nz
    det = c00 * c11 - c01 * c01
    ok = (c00 > 0.0) & (det > 0.0)
    det = det if ok else 1.0
    i00, i11, i01 = c11 / det, c00 / det, -c01 / det
    ma = -(i00 * c02 + i01 * c12)
    mb = -(i01 * c02 + i11 * c12)
    kc = c22 + c02 * ma + c12 * mb
    ok = ok & (kc < 0.0)
    ea = math.sqrt(max(-kc * i00, 0.0))
    eb = math.sqrt(max(-kc * i11, 0.0))
    return f * (ma - ea) + cx, f * (ma + ea) + cx, f * (mb - eb) + cy, f * (mb + eb) + cy, ok


@njit(cache=True, error_model="numpy", nogil=True)
def _setup_view(PQ, N, n_valid, M, nr, fr, eps, consts, f64, cx64, cy64, H, W, oriented, cull, G):
    """Steps 1-3 for the points ``0 .. n_valid - 1`` of one (cloud, view) pair.

    ``PQ`` is the cloud's ``[7 N]`` rows ``px, py, pz, nx, ny, nz, r``. Writes the record ``G[16 i ..
    16 i + 15] = (x, y, z, n'x, n'y, n'z, s, thr, u0, v0, h^2, r_lo, r_hi, c_lo, c_hi, keep)`` (``thr =
    r r - |p|^2``; the sprite, tightened for oriented disks; ``keep``: visible with a non-empty sprite;
    the integers as ``T`` values, exact). One input and one output array with constant offsets, no
    branches and no calls: LLVM vectorizes the loop.
    """
    half, one, zero = consts[0], consts[1], consts[2]
    f, cx, cy, maxr = consts[4], consts[5], consts[6], consts[7]
    m00, m01, m02, m03 = M[0, 0], M[0, 1], M[0, 2], M[0, 3]
    m10, m11, m12, m13 = M[1, 0], M[1, 1], M[1, 2], M[1, 3]
    m20, m21, m22, m23 = M[2, 0], M[2, 1], M[2, 2], M[2, 3]
    Wf, Hf = float(W), float(H)
    big = 4.0 * (Wf + Hf)
    for i in range(n_valid):
        px, py, pz = PQ[i], PQ[N + i], PQ[2 * N + i]
        qx, qy, qz = PQ[3 * N + i], PQ[4 * N + i], PQ[5 * N + i]
        r = PQ[6 * N + i]
        x = ((m00 * px + m01 * py) + m02 * pz) + m03
        y = ((m10 * px + m11 * py) + m12 * pz) + m13
        z = ((m20 * px + m21 * py) + m22 * pz) + m23
        nx = (m00 * qx + m01 * qy) + m02 * qz
        ny = (m10 * qx + m11 * qy) + m12 * qz
        nz = (m20 * qx + m21 * qy) + m22 * qz
        s = (nx * x + ny * y) + nz * z
        facing = (-s > eps) if cull else (abs(s) > eps)
        ok = (r > zero) & (z >= nr) & (z <= fr) & facing
        u0 = (f * x) / z + cx
        v0 = (f * y) / z + cy
        h = (f * r) / z
        h = maxr if maxr < h else h
        c_lo = max(math.ceil(min(max(float((u0 - h) - half), -1.0), Wf)), 0)
        c_hi = min(math.floor(min(max(float((u0 + h) - half), -1.0), Wf)), W - 1)
        r_lo = max(math.ceil(min(max(float((v0 - h) - half), -1.0), Hf)), 0)
        r_hi = min(math.floor(min(max(float((v0 + h) - half), -1.0), Hf)), H - 1)
        if oriented:  # tighten to the projected ellipse (+1 px margin; cannot change the result)
            ul, uh, vl, vh, e_ok = _ellipse_bbox(float(x), float(y), float(z), float(nx), float(ny),
                                                 float(nz), float(s), float(r), f64, cx64, cy64)
            e_ok = e_ok & math.isfinite(ul) & math.isfinite(uh) & math.isfinite(vl) & math.isfinite(vh)
            e_c_lo = math.ceil(min(max(ul - 1.5, -big), big))
            e_c_hi = math.floor(min(max(uh + 0.5, -big), big))
            e_r_lo = math.ceil(min(max(vl - 1.5, -big), big))
            e_r_hi = math.floor(min(max(vh + 0.5, -big), big))
            c_lo = max(c_lo, e_c_lo) if e_ok else c_lo
            c_hi = min(c_hi, e_c_hi) if e_ok else c_hi
            r_lo = max(r_lo, e_r_lo) if e_ok else r_lo
            r_hi = min(r_hi, e_r_hi) if e_ok else r_hi
        g = 16 * i
        G[g], G[g + 1], G[g + 2] = x, y, z
        G[g + 3], G[g + 4], G[g + 5], G[g + 6] = nx, ny, nz, s
        G[g + 7] = r * r - ((x * x + y * y) + z * z)
        G[g + 8], G[g + 9], G[g + 10] = u0, v0, h * h
        G[g + 11], G[g + 12], G[g + 13], G[g + 14] = r_lo, r_hi, c_lo, c_hi
        G[g + 15] = one if ok & (c_lo <= c_hi) & (r_lo <= r_hi) else zero


@njit(cache=True, error_model="numpy", nogil=True)
def _render_view(PQ, N, n_valid, M, nr, fr, eps, atab, btab, uc, vc, consts, f64, cx64, cy64, oriented, cull,
                 out):
    """One (cloud, view) pair into ``out`` (``[H, W]`` int64); ``PQ``: the cloud's ``[7 N]`` inputs."""
    H, W = out.shape
    one, zero, c0025 = consts[1], consts[2], consts[3]
    G = np.empty(16 * n_valid, PQ.dtype)
    _setup_view(PQ, N, n_valid, M, nr, fr, eps, consts, f64, cx64, cy64, H, W, oriented, cull, G)

    # z-buffer rows padded by _LANES columns: a sprite row is drawn in blocks of _LANES pixels (a
    # fixed trip count, which LLVM vectorizes); the lanes past the row's end are masked
    Wp = W + _LANES
    zd = np.full(H * Wp, np.inf, dtype=np.float32)
    zi = np.full(H * Wp, _NO_POINT, dtype=np.int32)
    lanes = np.uint64(_LANES)

    # ---- steps 4-5: fragments and z-buffer ----
    for i in range(n_valid):
        g = 16 * i
        if G[g + 15] == 0:
            continue
        pid = np.int32(i)
        x, y, z, nx, ny, nz = G[g], G[g + 1], G[g + 2], G[g + 3], G[g + 4], G[g + 5]
        s, thr, u0, v0, h2 = G[g + 6], G[g + 7], G[g + 8], G[g + 9], G[g + 10]
        r_lo, r_hi, c_lo, c_hi = int(G[g + 11]), int(G[g + 12]), int(G[g + 13]), int(G[g + 14])
        x2, y2, z2 = x + x, y + y, z + z
        z32 = np.float32(z)
        for row in range(r_lo, r_hi + 1):
            bb = btab[row]
            nybz = ny * bb + nz
            b2p1 = bb * bb + one
            ybz2 = y2 * bb + z2
            dv = vc[row] - v0
            dv2 = dv * dv
            for c0 in range(c_lo, c_hi + 1, _LANES):
                seg = np.uint64(min(c_hi + 1 - c0, _LANES))
                base = np.uint64(row * Wp + c0)
                a0 = np.uint64(c0)
                if oriented:
                    for j in range(lanes):
                        aa = atab[a0 + j]
                        den = nx * aa + nybz
                        t = s / den
                        dd = aa * aa + b2p1
                        dp2 = x2 * aa + ybz2
                        gg = (t * dd - dp2) * t
                        d32 = np.float32(t)
                        p = base + j
                        cur = zd[p]
                        ci = zi[p]
                        win = ((gg <= thr) & (den * den >= c0025 * dd) & (t > zero)
                               & ((d32 < cur) | ((d32 == cur) & (pid < ci))) & (j < seg))
                        zd[p] = d32 if win else cur
                        zi[p] = pid if win else ci
                else:
                    for j in range(lanes):
                        du = uc[a0 + j] - u0
                        e = du * du + dv2
                        p = base + j
                        cur = zd[p]
                        ci = zi[p]
                        win = (e <= h2) & ((z32 < cur) | ((z32 == cur) & (pid < ci))) & (j < seg)
                        zd[p] = z32 if win else cur
                        zi[p] = pid if win else ci

    for row in range(H):
        for col in range(W):
            pi = zi[row * Wp + col]
            out[row, col] = -1 if pi == _NO_POINT else pi


@njit(cache=True, error_model="numpy", nogil=True)
def _render_views(PQ, L, M, near, far, eps, atab, btab, uc, vc, consts, f64, cx64, cy64, oriented, cull, out,
                  bv_lo, bv_hi):
    """The flat (cloud, view) pairs ``bv_lo .. bv_hi - 1`` (runs without the GIL)."""
    V = M.shape[1]
    N = PQ.shape[1] // 7
    for bv in range(bv_lo, bv_hi):
        b = bv // V
        v = bv - b * V
        _render_view(PQ[b], N, L[b], M[b, v], near[b], far[b], eps[b], atab, btab, uc, vc, consts, f64, cx64,
                     cy64, oriented, cull, out[b, v])


def rasterize_views(points: np.ndarray, normals: np.ndarray, radii: np.ndarray, lengths: np.ndarray,
                    world_to_cam: np.ndarray, image_size: int, focal: float, near: np.ndarray,
                    far: np.ndarray, normal_eps: np.ndarray, oriented: bool, cull_backfaces: bool,
                    max_radius_px: float, out: np.ndarray, num_threads: int = 1) -> None:
    """Render every (cloud, view) index image into ``out`` (``[B, V, H, W]`` int64, C-contiguous).

    Arrays as in :func:`bishtorch.ops.rasterize.rasterize_surfels`, all already in the float dtype
    ``T`` of ``points`` (float32 or float64) and C-contiguous; ``near``, ``far``, ``normal_eps`` are
    ``[B]``; ``lengths`` is int64 and at most ``N`` (``N < 2^31 - 1``). ``num_threads`` Python threads
    render disjoint blocks of views (the kernel releases the GIL).
    """
    T = points.dtype.type
    W = H = int(image_size)
    f = float(focal)
    cx, cy = W / 2, H / 2
    # pixel-centre ray coordinates: float64, then rounded to T (definition, step 4)
    # (the column tables have _LANES extra finite entries for the masked lanes of a block)
    atab = (((np.arange(W + _LANES, dtype=np.float64) + 0.5) - cx) / f).astype(T)
    btab = (((np.arange(H, dtype=np.float64) + 0.5) - cy) / f).astype(T)
    uc = (np.arange(W + _LANES) + 0.5).astype(T)  # T(col + 0.5)
    vc = (np.arange(H) + 0.5).astype(T)
    consts = np.array([0.5, 1.0, 0.0, 0.0025, f, cx, cy, float(max_radius_px)], dtype=np.float64).astype(T)
    B, N = radii.shape
    # per cloud, the rows px, py, pz, nx, ny, nz, r (one contiguous input for the setup loop)
    PQ = np.concatenate([points.transpose(0, 2, 1), normals.transpose(0, 2, 1), radii[:, None, :]], axis=1)
    PQ = np.ascontiguousarray(PQ, dtype=T).reshape(B, 7 * N)
    V = world_to_cam.shape[1]
    args = (PQ, lengths, world_to_cam, near, far, normal_eps, atab, btab, uc, vc, consts, f, cx, cy,
            bool(oriented), bool(cull_backfaces), out)
    BV = B * V
    nt = max(1, min(int(num_threads), BV))
    if nt == 1:
        _render_views(*args, 0, BV)
        return
    # interleaved blocks of a few views each, so that a slow thread (a shared CPU) delays little
    step = max(1, min(4, BV // (4 * nt)))
    blocks = [(lo, min(lo + step, BV)) for lo in range(0, BV, step)]
    with ThreadPoolExecutor(nt) as pool:
        for fut in [pool.submit(_render_views, *args, lo, hi) for lo, hi in blocks]:
            fut.result()
