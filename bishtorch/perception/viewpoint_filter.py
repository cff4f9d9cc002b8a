"""Viewpoint-aware filter of the virtual views (paper section III-B, bish_spec.md section 3.5).

A virtual view ``A_k`` of an object cluster ``T`` is kept when at least one real scan pose ``P_i`` is
compatible with it. With ``t`` the centre the renderer aims at (the cluster's bounding-box centre, as
:func:`bishtorch.pipeline.render.render_views` places the cameras), ``z_k`` the view's principal axis (pointing
at ``t``), ``rho_max = max_j ||t_j - t||`` and ``O_A = t - rho_max z_k`` (the view's point on the sphere of
radius ``rho_max``, *not* the camera position at ``rho_proj``), ``O_P`` / ``z_P`` the scan pose's optical
centre / principal axis, and the observation ray ``o = O_A - O_P`` (sensor -> object, the paper's formula),
the four conditions are, as tensors ``[V, P]``:

1. ``alpha = arccos(<o, z_P> / |o|) < alpha_max`` (``O_A`` in the sensor's field of view).
2. ``beta = arccos(<o, z_k> / |o|) < beta_max`` (virtual and real viewing directions similar).
3. ``r_min < |o| < r_max`` (sensor range).
4. No surfel of the scene map on the segment ``O_P -> O_A``. The paper does not say how a surfel meets the
   segment; the test used here: surfel ``j`` (centre ``q_j``, radius ``r_j``) occludes when its centre projects
   onto the segment at parameter ``0 <= t <= 1 - end_margin / |o|`` and lies within
   ``max(radius_scale * r_j, min_radius)`` of it (a capsule of the surfel's radius around the segment, without
   end caps), for at least ``min_hits`` surfels. The last ``end_margin`` before ``O_A`` is excluded because
   ``O_A`` touches the cluster's own bounding sphere: with condition 2 the segment stays outside that sphere,
   but surfels of ``T`` near ``O_A`` lie within a radius of it. Surfels of ``T`` elsewhere do count (the paper
   uses the full cloud ``Sigma``). By default only pairs passing 1-3 are tested (``all_pairs=False``); untested
   pairs read ``unoccluded = True`` and ``tested = False``.

When no view survives, ``on_empty`` decides: ``"all"`` (default) keeps every view and sets ``fallback`` (with
a ``RuntimeWarning``), since BiSH-PA cannot run on zero views; ``"none"`` returns an all-False mask (the
segmenter then raises); ``"raise"`` raises ``ValueError``.
"""

import math
import warnings
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
from torch import Tensor

from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.views import ViewsCfg, camera_distance, camera_poses, cloud_frame, view_rotations

__all__ = ["ViewFilterCfg", "ViewFilterResult", "ViewGeometry", "view_geometry", "pair_conditions",
           "segments_occluded", "viewpoint_filter"]


@dataclass(frozen=True)
class ViewFilterCfg:
    """Viewpoint-aware filter settings (paper Table I for the first four; radians, metres).

    Attributes:
        alpha_max: condition 1, field-of-view cone half angle.
        beta_max: condition 2, largest angle between the observation ray and the virtual principal axis.
        r_min, r_max: condition 3, sensor range (strict inequalities, as the paper).
        occlusion: apply condition 4.
        radius_scale, min_radius: occluder radius ``max(radius_scale * r_j, min_radius)``.
        end_margin: length of the segment's end at ``O_A`` ignored by the occlusion test.
        min_hits: occluding surfels needed to reject a pair.
        all_pairs: test occlusion for every pair, not only those passing conditions 1-3.
        on_empty: ``"all"``, ``"none"`` or ``"raise"`` when no view survives (module docstring).
        max_elems: bound on ``segments x points x 3`` elements per occlusion chunk.
        cell_size: edge [m] of the cells that bin the occluders so that only surfels near a segment are tested
            (same result, faster; :func:`segments_occluded`); ``None`` = test all pairs.
    """

    alpha_max: float = math.pi / 6
    beta_max: float = math.pi / 4
    r_min: float = 0.5
    r_max: float = 2.0
    occlusion: bool = True
    radius_scale: float = 1.0
    min_radius: float = 0.0
    end_margin: float = 0.02
    min_hits: int = 1
    all_pairs: bool = False
    on_empty: Literal["all", "none", "raise"] = "all"
    max_elems: int = 2**24
    cell_size: float | None = 0.04

    def __post_init__(self):
        if self.on_empty not in ("all", "none", "raise"):
            raise ValueError(f"on_empty must be 'all', 'none' or 'raise', got {self.on_empty!r}")
        if not 0 <= self.r_min < self.r_max or self.min_hits < 1:
            raise ValueError("need 0 <= r_min < r_max and min_hits >= 1")
        if self.cell_size is not None and not self.cell_size > 0:
            raise ValueError(f"cell_size must be positive or None, got {self.cell_size}")


class ViewGeometry(NamedTuple):
    """Virtual views of a cluster.

    Attributes:
        center: ``[3]`` bounding-box centre (the renderer's target).
        r_bb: ``[]`` half diagonal of the bounding box.
        rho_max: ``[]`` largest distance of a cluster point from ``center``.
        axes: ``[V, 3]`` unit principal axes ``z_k`` (pointing at ``center``).
        origins: ``[V, 3]`` ``O_A = center - rho_max z_k``.
        poses: ``[V, 4, 4]`` the renderer's camera-to-world poses (at ``rho_proj``), world frame.
    """

    center: Tensor
    r_bb: Tensor
    rho_max: Tensor
    axes: Tensor
    origins: Tensor
    poses: Tensor


class ViewFilterResult(NamedTuple):
    """Output of :func:`viewpoint_filter` (``V`` virtual views, ``P`` scan poses).

    Attributes:
        mask: ``[V]`` bool views to use (``BishSegmenter.predict(cloud, views=mask)``), after the fallback.
        accepted: ``[V]`` bool views with a compatible scan pose (before the fallback).
        compatible: ``[V, P]`` bool, all four conditions.
        fov, direction, in_range, unoccluded: ``[V, P]`` bool, conditions 1, 2, 3, 4 (``unoccluded`` is True
            for pairs not tested).
        tested: ``[V, P]`` bool, pairs whose occlusion was tested.
        alpha, beta, distance: ``[V, P]`` the angles [rad] and ``|o|``.
        geometry: the :class:`ViewGeometry`.
        fallback: True when no view was accepted and ``on_empty="all"`` kept them all.
    """

    mask: Tensor
    accepted: Tensor
    compatible: Tensor
    fov: Tensor
    direction: Tensor
    in_range: Tensor
    unoccluded: Tensor
    tested: Tensor
    alpha: Tensor
    beta: Tensor
    distance: Tensor
    geometry: ViewGeometry
    fallback: bool


def view_geometry(points: Tensor, views: ViewsCfg = ViewsCfg(), render: RenderCfg = RenderCfg()) -> ViewGeometry:
    """Virtual view axes, ``O_A`` points and renderer poses of a cluster ``points [N, 3]`` (dtype / device kept)."""
    if points.dim() != 2 or points.shape[-1] != 3 or points.shape[0] == 0:
        raise ValueError(f"cluster points must be [N, 3] with N >= 1, got {tuple(points.shape)}")
    if not bool(torch.isfinite(points).all()):
        raise ValueError("non-finite cluster points")
    n = torch.tensor([points.shape[0]], device=points.device)
    center, r_bb = cloud_frame(points[None], n)
    rho_max = torch.linalg.vector_norm(points - center, dim=-1).max()
    rot = view_rotations(views).to(points.dtype).to(points.device)     # [V, 3, 3], as render_views
    f = float(render.focal) if render.focal is not None else float(render.image_size)
    poses = camera_poses(rot, camera_distance(r_bb, f, int(render.image_size)))[0]
    poses[:, :3, 3] += center
    axes = rot[:, :, 2]
    return ViewGeometry(center[0], r_bb[0], rho_max, axes, center - rho_max * axes, poses)


def pair_conditions(origins: Tensor, axes: Tensor, scan_poses: Tensor,
                    cfg: ViewFilterCfg = ViewFilterCfg()) -> tuple[Tensor, ...]:
    """Conditions 1-3 for every (view, scan pose) pair.

    Args:
        origins: ``[V, 3]`` points ``O_A``.
        axes: ``[V, 3]`` unit virtual principal axes.
        scan_poses: ``[P, 4, 4]`` camera-to-world poses (optical frame: ``z`` = principal axis).
        cfg: thresholds.

    Returns:
        ``(alpha, beta, distance, fov, direction, in_range)``, each ``[V, P]``.
    """
    o_p = scan_poses[:, :3, 3].to(origins)                                     # [P, 3]
    z_p = torch.nn.functional.normalize(scan_poses[:, :3, 2].to(origins), dim=-1)
    ray = origins[:, None, :] - o_p[None]                                      # [V, P, 3]
    dist = torch.linalg.vector_norm(ray, dim=-1)
    safe = dist.clamp(min=torch.finfo(dist.dtype).tiny)
    alpha = torch.arccos(((ray * z_p[None]).sum(-1) / safe).clamp(-1.0, 1.0))
    beta = torch.arccos(((ray * axes[:, None, :]).sum(-1) / safe).clamp(-1.0, 1.0))
    return (alpha, beta, dist, alpha < cfg.alpha_max, beta < cfg.beta_max,
            (dist > cfg.r_min) & (dist < cfg.r_max))


def segments_occluded(start: Tensor, end: Tensor, points: Tensor, radii: Tensor | float,
                      cfg: ViewFilterCfg = ViewFilterCfg()) -> Tensor:
    """Condition 4's test: does some surfel lie on each segment ``start -> end``?

    With ``cfg.cell_size`` set (the default), the surfels are first binned into cubic cells and only the
    surfels of cells that can reach a segment are tested (:func:`_hits_grid`); the per-(segment, surfel) test
    is the same, so the result equals the all-pairs test (``cell_size=None``, :func:`_hits_dense`).

    Args:
        start, end: ``[S, 3]`` segment ends (sensor centre, ``O_A``).
        points: ``[N, 3]`` surfel centres.
        radii: ``[N]`` surfel radii (or one float).
        cfg: ``radius_scale``, ``min_radius``, ``end_margin``, ``min_hits``, ``max_elems``, ``cell_size``.

    Returns:
        ``[S]`` bool, True = occluded (at least ``min_hits`` surfels in the capsule, module docstring).
    """
    S, N = start.shape[0], points.shape[0]
    if S == 0 or N == 0:
        return torch.zeros(S, dtype=torch.bool, device=start.device)
    pts = points.to(start)
    rad = torch.as_tensor(radii, dtype=start.dtype, device=start.device).expand(N)
    thr = torch.maximum(cfg.radius_scale * rad, torch.tensor(cfg.min_radius, dtype=start.dtype,
                                                                device=start.device))
    d = end - start                                                           # [S, 3]
    len2 = (d * d).sum(-1).clamp(min=torch.finfo(start.dtype).tiny)           # [S]
    t_max = (1.0 - cfg.end_margin / len2.sqrt()).clamp(min=0.0)               # [S]
    seg = (start, d, len2, t_max)
    if cfg.cell_size is None:
        hits = _hits_dense(seg, pts, thr, cfg.max_elems)
    else:
        hits = _hits_grid(seg, pts, thr, cfg.cell_size, cfg.max_elems)
    return hits >= cfg.min_hits


def _on_segment(rel: Tensor, d: Tensor, len2: Tensor, t_max: Tensor, thr: Tensor) -> Tensor:
    """The per-pair test (broadcasting): ``rel = q - start [..., 3]`` within ``thr`` of ``start + t d``,
    ``0 <= t <= t_max``."""
    t = (rel * d).sum(-1) / len2
    dist = torch.linalg.vector_norm(rel - t[..., None] * d, dim=-1)
    return (t >= 0) & (t <= t_max) & (dist < thr)


def _hits_dense(seg: tuple, pts: Tensor, thr: Tensor, max_elems: int) -> Tensor:
    """``[S]`` surfels on each segment, all ``S x N`` pairs tested (chunked over the surfels)."""
    start, d, len2, t_max = seg
    S, N = start.shape[0], pts.shape[0]
    hits = torch.zeros(S, dtype=torch.long, device=start.device)
    step = max(1, max_elems // (3 * S))
    for n0 in range(0, N, step):
        rel = pts[None, n0:n0 + step] - start[:, None, :]                     # [S, n, 3]
        on = _on_segment(rel, d[:, None, :], len2[:, None], t_max[:, None], thr[None, n0:n0 + step])
        hits += on.sum(-1)
    return hits


def _hits_grid(seg: tuple, pts: Tensor, thr: Tensor, cell: float, max_elems: int) -> Tensor:
    """``[S]`` surfels on each segment, testing only the surfels of cells near it.

    Surfels are binned into cubes of edge ``cell`` over their bounding box (``cell`` doubled until the box holds
    at most ``8 N`` cells; no sorting). A surfel ``j`` on a segment lies within ``thr_j`` of a point of it, so the
    centre ``c`` of its cell lies within ``R_c = sqrt(3) / 2 * cell + max_{j in c} thr_j`` of the segment
    (triangle inequality): cells farther than ``R_c`` (plus a rounding margin) are skipped, and the surfels of
    the other cells go through the same per-pair test as :func:`_hits_dense`.
    """
    start, d, len2, t_max = seg
    S, N, dev = start.shape[0], pts.shape[0], start.device
    lo, hi = torch.aminmax(pts, dim=0)
    while True:
        dims = ((hi - lo) / cell).floor().long() + 1
        if int(dims.prod()) <= max(8 * N, 64):
            break
        cell *= 2.0
    ijk = torch.minimum(((pts - lo) / cell).floor().long(), dims - 1)
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]          # [N] cell id
    G = int(dims.prod())
    r_max = torch.zeros(G, dtype=pts.dtype, device=dev).scatter_reduce_(0, key, thr, "amax", include_self=False)
    occ = torch.nonzero(torch.bincount(key, minlength=G)).flatten()            # [C] occupied cells
    zc = occ % dims[2]
    yc = (occ // dims[2]) % dims[1]
    xc = occ // (dims[2] * dims[1])
    centre = lo + (torch.stack([xc, yc, zc], 1).to(pts.dtype) + 0.5) * cell  # [C, 3]
    margin = 1e-3 * cell + 64 * torch.finfo(pts.dtype).eps * (1.0 + float(torch.maximum(lo.abs(), hi.abs()).max()))
    bound = r_max[occ] + (0.5 * 3 ** 0.5 * cell + margin)                    # [C]
    slot = torch.empty(G, dtype=torch.long, device=dev)
    slot[occ] = torch.arange(occ.shape[0], device=dev)
    cid = slot[key]                                                           # [N] occupied-cell index
    # Coarse: distance of every occupied cell's centre to every segment (clamped to [0, t_max]).
    C = occ.shape[0]
    near = torch.empty(S, C, dtype=torch.bool, device=dev)
    step = max(1, max_elems // (3 * S))
    for c0 in range(0, C, step):
        rel = centre[None, c0:c0 + step] - start[:, None, :]                  # [S, c, 3]
        t = torch.minimum(((rel * d[:, None, :]).sum(-1) / len2[:, None]).clamp(min=0.0), t_max[:, None])
        dist = torch.linalg.vector_norm(rel - t[..., None] * d[:, None, :], dim=-1)
        near[:, c0:c0 + step] = dist < bound[None, c0:c0 + step]
    hits = torch.zeros(S, dtype=torch.long, device=dev)
    cand = torch.nonzero(near.any(0)[cid]).flatten()                          # [M] surfels near some segment
    # Fine: the dense test on the (segment, surfel) pairs of near cells, chunked over the surfels.
    for m0 in range(0, cand.shape[0], step):
        j = cand[m0:m0 + step]
        s_, k = torch.nonzero(near[:, cid[j]], as_tuple=True)
        j_ = j[k]
        on = _on_segment(pts[j_] - start[s_], d[s_], len2[s_], t_max[s_], thr[j_])
        hits += torch.bincount(s_[on], minlength=S)
    return hits


def viewpoint_filter(cluster, scan_poses: Tensor, surfels=None, cfg: ViewFilterCfg = ViewFilterCfg(),
                     views: ViewsCfg = ViewsCfg(), render: RenderCfg = RenderCfg(),
                     radii: Tensor | float | None = None) -> ViewFilterResult:
    """Accept the virtual views of a cluster that some scan pose saw (conditions 1-4).

    Args:
        cluster: the object cluster: a :class:`~bishtorch.structures.SurfelCloud` or ``[N, 3]`` points
            (world frame); its dtype / device drive the computation.
        scan_poses: ``[P, 4, 4]`` (or ``[4, 4]``) camera-to-world scan poses.
        surfels: the scene map for condition 4: a :class:`~bishtorch.sensor.frames.SurfelMap`, a
            :class:`SurfelCloud`, ``[M, 3]`` points (with ``radii``), or None (condition 4 skipped).
        cfg: thresholds and occlusion test.
        views, render: the segmenter's view pattern and renderer (they fix the views' order and poses).
        radii: ``[M]`` or a float, occluder radii when ``surfels`` is a tensor.

    Returns:
        The :class:`ViewFilterResult`.

    Raises:
        ValueError: bad shapes, an empty cluster, or no view accepted with ``on_empty="raise"``.
    """
    pts = cluster if isinstance(cluster, Tensor) else cluster.points
    geo = view_geometry(pts, views, render)
    T = torch.as_tensor(scan_poses)
    if T.dim() == 2:
        T = T[None]
    if T.dim() != 3 or tuple(T.shape[-2:]) != (4, 4) or T.shape[0] == 0:
        raise ValueError(f"scan poses must be [P, 4, 4] with P >= 1, got {tuple(T.shape)}")
    T = T.to(device=pts.device, dtype=pts.dtype)
    alpha, beta, dist, fov, direction, in_range = pair_conditions(geo.origins, geo.axes, T, cfg)
    V, P = fov.shape
    unoccluded = torch.ones(V, P, dtype=torch.bool, device=pts.device)
    tested = torch.zeros_like(unoccluded)
    if cfg.occlusion and surfels is not None:
        if isinstance(surfels, Tensor):
            occ_pts = surfels
            occ_rad = 0.0 if radii is None else radii
        else:
            occ_pts, occ_rad = surfels.points, surfels.radii
        if occ_pts.dim() != 2 or occ_pts.shape[-1] != 3:
            raise ValueError(f"surfel points must be [M, 3], got {tuple(occ_pts.shape)}")
        tested = torch.ones_like(unoccluded) if cfg.all_pairs else fov & direction & in_range
        vi, pi = torch.nonzero(tested, as_tuple=True)
        occluded = segments_occluded(T[pi, :3, 3], geo.origins[vi], occ_pts.to(pts.device), occ_rad, cfg)
        unoccluded[vi, pi] = ~occluded
    compatible = fov & direction & in_range & unoccluded
    accepted = compatible.any(1)
    mask, fallback = accepted, False
    if not bool(accepted.any()):
        if cfg.on_empty == "raise":
            raise ValueError("viewpoint filter: no virtual view is compatible with the scan poses")
        if cfg.on_empty == "all":
            warnings.warn("viewpoint filter: no view accepted, falling back to all views", RuntimeWarning,
                          stacklevel=2)
            mask, fallback = torch.ones_like(accepted), True
    return ViewFilterResult(mask, accepted, compatible, fov, direction, in_range, unoccluded, tested, alpha,
                            beta, dist, geo, fallback)
