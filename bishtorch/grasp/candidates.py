"""GPD-style part-targeted grasp candidates as batched tensor ops (atenpas/gpd ``candidate/``; reference_notes
B.1 and B.5).

Pipeline of :func:`generate_grasps` (``S`` samples, ``O`` orientations per sample, ``C = S * O`` hypotheses,
``P`` finger placements, ``N`` scene points):

1. :func:`sample_part_points`: ``S`` seeded random points of the target part (GPD ``num_samples``).
2. :func:`local_frames`: GPD's ``LocalFrame`` from the scene normals within ``nn_radius_frames`` of each sample:
   ``M = sum n n^T``; eigenvector of the largest eigenvalue = normal (flipped to agree with the mean normal), of
   the smallest = curvature axis; binormal = curvature axis x normal.
3. :func:`hand_orientations`: frame ``[normal, binormal, curvature_axis]`` turned 180 deg about the binormal
   (approach into the surface), then about each of ``hand_axes`` by ``num_orientations`` angles in
   ``[-pi/2, pi/2)``.
4. :func:`search_hands`: GPD's ``FingerHand`` on the scene points within ``HandCfg.nn_radius`` of the sample,
   in the hand frame and cropped to ``|z| < hand_height / 2``. Fingertips at ``x = bite``, finger base at
   ``bite - hand_depth``; a hypothesis needs a point in front of the tips and none behind the base (GPD's palm
   test); of the ``P`` lateral placements whose two finger slabs hold no point with ``x < bite`` the middle
   one is taken, then pushed forward in ``deepen_step`` steps while both fingers and the palm stay free, up to
   ``hand_depth``. Closing region: ``bite - hand_depth < x < bite`` between the fingers; it must hold a point
   and at least ``min_part_points`` points of the part. Width = lateral extent of its points.
5. :func:`gripper_collision`: the two finger boxes and the palm box of the final pose against the whole scene
   cloud (all objects and the table), inflated by ``collision_margin``.

Each step is a reduction over (hypothesis, neighbour) pairs, processed in chunks of at most ``chunk_elements``
tensor elements, so memory stays bounded. Deviation from GPD: the deepening uses the exact step grid
``init_bite + k * deepen_step <= hand_depth`` (GPD accumulates floats and may drop the last step).
Pose convention: :mod:`bishtorch.grasp.hand`.
"""

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import torch
from torch import Tensor

from bishtorch.grasp.hand import HandCfg

__all__ = ["GraspError", "CandidateCfg", "Grasps", "STAGES", "HandSearch", "generate_grasps", "sample_part_points",
           "local_frames", "hand_orientations", "finger_spacing", "search_hands", "gripper_collision",
           "hand_local_points"]

# Cumulative validity stages of a hypothesis, in order (Grasps.stages columns).
STAGES = ("sampled", "palm_free", "fingers_free", "closing_nonempty", "part_support", "collision_free")


class GraspError(ValueError):
    """Grasp planning cannot start (e.g. no point of the target part); the message names the cause."""


@dataclass(frozen=True)
class CandidateCfg:
    """Candidate generation settings (GPD names where they exist).

    Attributes:
        num_samples: sampled part points (GPD ``num_samples``; all part points when fewer).
        num_orientations: hand orientations per rotation axis (GPD ``num_orientations``).
        hand_axes: rotation axes of the flipped local frame (0 normal, 1 binormal, 2 curvature axis; GPD
            ``hand_axes``, default the curvature axis only).
        num_finger_placements: lateral placements ``P`` (GPD ``num_finger_placements``).
        nn_radius_frames: neighbourhood radius of the local frames [m] (GPD ``nn_radius``).
        deepen: push the hand forward after the placement search (GPD ``deepen_hand``).
        deepen_step: forward step [m] (GPD's ``DEEPEN_STEP_SIZE``).
        min_part_points: part points required in the closing region (GPD requires any point: 1).
        collision_margin: inflation of the gripper boxes in the scene collision test [m].
        chunk_elements: upper bound on the elements of one intermediate tensor.
        seed: sampling seed.
    """

    num_samples: int = 30
    num_orientations: int = 8
    hand_axes: tuple[int, ...] = (2,)
    num_finger_placements: int = 10
    nn_radius_frames: float = 0.01
    deepen: bool = True
    deepen_step: float = 0.005
    min_part_points: int = 5
    collision_margin: float = 0.0
    chunk_elements: int = 1 << 22
    seed: int = 0

    def __post_init__(self):
        if self.num_samples < 1 or self.num_orientations < 1 or self.num_finger_placements < 1:
            raise ValueError("num_samples, num_orientations and num_finger_placements must be >= 1")
        if not self.hand_axes or any(a not in (0, 1, 2) for a in self.hand_axes):
            raise ValueError(f"hand_axes must be a non-empty subset of (0, 1, 2), got {self.hand_axes}")
        if self.deepen_step <= 0 or self.nn_radius_frames <= 0:
            raise ValueError("deepen_step and nn_radius_frames must be positive")


@dataclass(frozen=True)
class Grasps:
    """Grasp hypotheses (``G`` rows), one per (sample, orientation).

    Attributes:
        poses: ``[G, 4, 4]`` ``world <- hand``: columns approach (x), binormal = closing direction (y), hand
            axis (z); origin at the finger base, centred between the fingers (:mod:`bishtorch.grasp.hand`).
        width: ``[G]`` lateral extent of the closing-region points [m] (GPD's grasp width; 0 when empty).
        bite: ``[G]`` fingertip depth past the sample along the approach [m].
        num_closing: ``[G]`` int64 scene points in the closing region.
        num_part: ``[G]`` int64 part points in the closing region.
        sample_index: ``[G]`` int64 row of the sample point in the scene cloud.
        orientation: ``[G]`` int64 orientation index (``hand_axes``-major, then angle).
        placement: ``[G]`` int64 finger placement (``-1``: none).
        stages: ``[G, len(STAGES)]`` bool, cumulative: column ``k`` = passed every stage up to ``STAGES[k]``.
        stage_counts: hypotheses that passed each stage, counted before any row selection.
    """

    poses: Tensor
    width: Tensor
    bite: Tensor
    num_closing: Tensor
    num_part: Tensor
    sample_index: Tensor
    orientation: Tensor
    placement: Tensor
    stages: Tensor
    stage_counts: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    @property
    def valid(self) -> Tensor:
        """``[G]`` bool: passed every stage."""
        return self.stages[:, -1]

    @property
    def approach(self) -> Tensor:
        """``[G, 3]`` approach directions."""
        return self.poses[:, :3, 0]

    @property
    def closing(self) -> Tensor:
        """``[G, 3]`` closing directions (binormal)."""
        return self.poses[:, :3, 1]

    def select(self, index: Tensor) -> "Grasps":
        """Rows ``index`` (bool mask ``[G]`` or int64 indices); ``stage_counts`` is kept."""
        return Grasps(*(getattr(self, k)[index] for k in _ROW_FIELDS), stage_counts=dict(self.stage_counts))


_ROW_FIELDS = ("poses", "width", "bite", "num_closing", "num_part", "sample_index", "orientation", "placement",
               "stages")


class HandSearch(NamedTuple):
    """Result of :func:`search_hands` for ``C = S * O`` hypotheses (row ``s * O + o``).

    Attributes:
        rotations: ``[C, 3, 3]`` hand orientations (columns approach, binormal, axis).
        origins: ``[C, 3]`` hand origins (finger base centre).
        bite: ``[C]``; placement: ``[C]`` int64 (``-1`` none); width: ``[C]``;
        num_closing, num_part: ``[C]`` int64;
        palm_free, fingers_free: ``[C]`` bool stage masks.
    """

    rotations: Tensor
    origins: Tensor
    bite: Tensor
    placement: Tensor
    width: Tensor
    num_closing: Tensor
    num_part: Tensor
    palm_free: Tensor
    fingers_free: Tensor


def _check_cloud(points: Tensor, normals: Tensor | None = None):
    if points.dim() != 2 or points.shape[-1] != 3:
        raise ValueError(f"expected points of shape [N, 3], got {tuple(points.shape)}")
    if normals is not None and normals.shape != points.shape:
        raise ValueError(f"normals {tuple(normals.shape)} must match points {tuple(points.shape)}")


def _radius_pairs(centres: Tensor, points: Tensor, radius: float, chunk_elements: int) -> tuple[Tensor, Tensor]:
    """``(centre index [Q], point index [Q])`` of every pair with ``|p - c|^2 <= radius^2``, sorted by centre.

    Candidates come from a bounding-box crop and ``|c|^2 + |p|^2 - 2 c.p`` (a matmul, with a rounding slack);
    membership is then decided on the exact ``sum((p - c)^2)``.
    """
    empty = torch.zeros(0, dtype=torch.long, device=points.device)
    if centres.shape[0] == 0 or points.shape[0] == 0:
        return empty, empty
    lo, hi = centres.min(0).values - radius, centres.max(0).values + radius
    keep = torch.nonzero(((points >= lo) & (points <= hi)).all(-1), as_tuple=True)[0]
    sub = points[keep]
    if sub.shape[0] == 0:
        return empty, empty
    pn = (sub * sub).sum(-1)
    cn = (centres * centres).sum(-1)
    r2 = radius * radius
    slack = 16 * torch.finfo(points.dtype).eps * (float(cn.max()) + float(pn.max()) + r2)
    rows = max(1, chunk_elements // sub.shape[0])
    ci, pi = [], []
    for start in range(0, centres.shape[0], rows):
        c = centres[start:start + rows]
        d2 = cn[start:start + rows, None] + pn[None] - 2 * (c @ sub.T)  # [c, N']
        a, b = torch.nonzero(d2 <= r2 + slack, as_tuple=True)
        near = torch.nonzero(d2[a, b] > r2 - slack, as_tuple=True)[0]  # only these need the exact distance
        drop = near[((sub[b[near]] - c[a[near]]) ** 2).sum(-1) > r2]
        ok = torch.ones_like(a, dtype=torch.bool)
        ok[drop] = False
        ci.append(a[ok] + start)
        pi.append(keep[b[ok]])
    return torch.cat(ci), torch.cat(pi)


def sample_part_points(part_mask: Tensor, num_samples: int, seed: int = 0) -> Tensor:
    """``num_samples`` distinct random rows of ``part_mask [N]`` (all when fewer), as int64 ``[S]``.

    Seeded with a CPU generator, so the draw is the same on every device.
    """
    idx = torch.nonzero(part_mask, as_tuple=True)[0]
    g = torch.Generator().manual_seed(seed)
    perm = torch.randperm(idx.shape[0], generator=g)[:num_samples]
    return idx[perm.to(idx.device)]


def local_frames(points: Tensor, normals: Tensor, samples: Tensor, radius: float = 0.01,
                 chunk_elements: int = 1 << 22) -> Tensor:
    """GPD's ``LocalFrame`` of each sample from the normals within ``radius`` (the sample included).

    Args:
        points: ``[N, 3]`` scene points; normals: ``[N, 3]`` unit normals.
        samples: ``[S]`` int64 rows of the sample points.
        radius: neighbourhood radius [m].

    Returns:
        ``[S, 3, 3]`` frames, columns (normal, binormal, curvature axis), right-handed.
    """
    _check_cloud(points, normals)
    S = samples.shape[0]
    si, pi = _radius_pairs(points[samples], points, radius, chunk_elements)
    outer = (normals[:, :, None] * normals[:, None, :]).reshape(-1, 9)  # [N, 9]
    M = torch.zeros(S, 9, dtype=points.dtype, device=points.device).index_add_(0, si, outer[pi]).reshape(S, 3, 3)
    avg = torch.zeros(S, 3, dtype=points.dtype, device=points.device).index_add_(0, si, normals[pi])
    _, vec = torch.linalg.eigh(M)  # ascending eigenvalues
    curv, normal = vec[..., 0], vec[..., 2]
    normal = torch.where(((avg * normal).sum(-1) < 0)[:, None], -normal, normal)
    binormal = torch.linalg.cross(curv, normal)
    return torch.stack([normal, binormal, curv], dim=-1)


def _axis_rotation(angles: Tensor, axis: int) -> Tensor:
    """``[K]`` angles -> ``[K, 3, 3]`` rotations about coordinate axis ``axis``."""
    c, s = torch.cos(angles), torch.sin(angles)
    R = torch.zeros(angles.shape[0], 3, 3, dtype=angles.dtype, device=angles.device)
    i, j = [k for k in range(3) if k != axis]
    R[:, axis, axis] = 1.0
    R[:, i, i], R[:, i, j], R[:, j, i], R[:, j, j] = c, -s, s, c
    return R


def hand_orientations(frames: Tensor, num_orientations: int = 8, hand_axes: tuple[int, ...] = (2,)) -> Tensor:
    """GPD's ``HandSet`` orientations: ``frame @ Ry(pi) @ R_axis(angle)``.

    Args:
        frames: ``[S, 3, 3]`` local frames (columns normal, binormal, curvature axis).
        num_orientations: angles per axis, evenly spaced in ``[-pi/2, pi/2)``.
        hand_axes: rotation axes (0, 1, 2) of the flipped frame.

    Returns:
        ``[S, A * num_orientations, 3, 3]`` hand orientations (columns approach, binormal, axis), axis-major.
    """
    angles = torch.linspace(-math.pi / 2, math.pi / 2, num_orientations + 1, dtype=frames.dtype,
                            device=frames.device)[:num_orientations]
    flip = torch.diag(torch.tensor([-1.0, 1.0, -1.0], dtype=frames.dtype, device=frames.device))  # Ry(pi)
    rots = torch.cat([_axis_rotation(angles, a) for a in hand_axes])  # [A*O, 3, 3]
    return (frames @ flip)[:, None] @ rots[None]


def finger_spacing(hand: HandCfg, num_placements: int, dtype=torch.float64, device=None) -> Tensor:
    """GPD's finger slabs: ``[2P]`` lateral lower edges; slab ``j`` is ``(a_j, a_j + finger_width)``.

    Left fingers ``0..P-1`` then right fingers ``P..2P-1``; placement ``i`` pairs slabs ``i`` and ``P + i``.
    """
    half = torch.linspace(0.0, hand.hand_outer_diameter - hand.finger_width, num_placements, dtype=dtype,
                          device=device)
    return torch.cat([half - hand.hand_outer_diameter + hand.finger_width, half])


def hand_local_points(points: Tensor, rotations: Tensor, origins: Tensor, pair_hand: Tensor,
                      pair_point: Tensor) -> Tensor:
    """``[Q, 3]`` points ``pair_point`` in the frames ``(rotations, origins)[pair_hand]``: ``R^T (p - o)``.

    ``pair_hand`` must be sorted (as :func:`_radius_pairs` returns it): one matmul per hand, no ``[Q, 3, 3]``
    gather.
    """
    d = points[pair_point] - origins[pair_hand]
    bounds = torch.searchsorted(pair_hand, torch.arange(rotations.shape[0] + 1, device=d.device)).tolist()
    out = torch.empty_like(d)
    for g in range(rotations.shape[0]):
        if bounds[g + 1] > bounds[g]:
            out[bounds[g]:bounds[g + 1]] = d[bounds[g]:bounds[g + 1]] @ rotations[g]
    return out


def _slab_min(x: Tensor, y: Tensor, c: Tensor, a: Tensor, base: int, P: int, w: float, out: Tensor):
    """``out[c * 2P + base + j] = min x`` over entries with ``a[base + j] < y < a[base + j] + w``.

    The slab edges are ``a[base] + j * spacing``: only the few ``j`` near ``(y - a[base]) / spacing`` can hold
    ``y``; each is confirmed with the exact comparison.
    """
    if P > 1:
        sp = float(a[base + 1] - a[base])
        t = torch.floor((y - a[base]) / sp).long()
        offsets = range(-1, math.ceil(w / sp) + 2)
    else:
        t, offsets = torch.zeros_like(c), (0,)
    for r in offsets:
        j = t - r
        ok = (j >= 0) & (j < P)
        jj = j.clamp(0, P - 1) + base
        ok &= (y > a[jj]) & (y < a[jj] + w)
        out.scatter_reduce_(0, (c * (2 * P) + jj)[ok], x[ok], "amin")


def search_hands(points: Tensor, part_mask: Tensor, samples: Tensor, rotations: Tensor, hand: HandCfg,
                 cfg: CandidateCfg = CandidateCfg()) -> HandSearch:
    """GPD's finger-placement search, deepening and closing region for every (sample, orientation).

    Args:
        points: ``[N, 3]`` scene points (collision and closing-region input).
        part_mask: ``[N]`` bool, the target part.
        samples: ``[S]`` int64 rows of the samples.
        rotations: ``[S, O, 3, 3]`` hand orientations (:func:`hand_orientations`).
        hand: hand geometry; cfg: settings.

    Returns:
        :class:`HandSearch` with ``C = S * O`` rows.
    """
    _check_cloud(points)
    S, O = rotations.shape[:2]
    C, P = S * O, cfg.num_finger_placements
    dt, dev = points.dtype, points.device
    a = finger_spacing(hand, P, dt, dev)  # [2P]
    w, half_h, depth = hand.finger_width, hand.hand_height / 2, hand.hand_depth
    rot_c = rotations.reshape(C, 3, 3)
    centre_s = points[samples]  # [S, 3]
    si, pi = _radius_pairs(centre_s, points, hand.nn_radius, cfg.chunk_elements)  # sample-neighbour pairs

    # Neighbours in every hand frame, cropped to |z| < hand_height / 2: entries (hypothesis, point, x, y).
    bounds = torch.searchsorted(si, torch.arange(S + 1, device=dev)).tolist()
    rows = max(1, cfg.chunk_elements // (3 * O))
    ent = []
    for s in range(S):
        for start in range(bounds[s], bounds[s + 1], rows):
            p = pi[start:min(start + rows, bounds[s + 1])]
            d = points[p] - centre_s[s]  # [q, 3]
            loc = (d @ rotations[s].permute(1, 0, 2).reshape(3, 3 * O)).reshape(-1, O, 3)  # [q, O, 3]: R^T d
            # Points at x >= hand_depth change no test below (every bite is <= hand_depth): dropped.
            q, o = torch.nonzero((loc[..., 2].abs() < half_h) & (loc[..., 0] < depth), as_tuple=True)
            ent.append((s * O + o, p[q], loc[q, o, 0], loc[q, o, 1]))
    if ent:
        c_e, p_e, x_e, y_e = (torch.cat(v) for v in zip(*ent, strict=True))
    else:
        c_e = p_e = torch.zeros(0, dtype=torch.long, device=dev)
        x_e = y_e = torch.zeros(0, dtype=dt, device=dev)

    # Nearest point along the approach, overall and per finger slab.
    xmin_all = torch.full((C,), math.inf, dtype=dt, device=dev).scatter_reduce_(0, c_e, x_e, "amin")
    xmin_slab = torch.full((C * 2 * P,), math.inf, dtype=dt, device=dev)
    _slab_min(x_e, y_e, c_e, a, 0, P, w, xmin_slab)
    _slab_min(x_e, y_e, c_e, a, P, P, w, xmin_slab)
    xmin_slab = xmin_slab.reshape(C, 2 * P)

    b0 = hand.init_bite
    palm_free = (xmin_all < b0) & (xmin_all >= b0 - depth)  # a point in front of the tips, none behind the base
    free = xmin_slab >= b0  # [C, 2P]
    hand_ok = palm_free[:, None] & free[:, :P] & free[:, P:]  # [C, P]
    fingers_free = hand_ok.any(-1)
    rank = (hand_ok.sum(-1) + 1) // 2  # GPD: hand_idx[ceil(n / 2) - 1], i.e. 1-based rank ceil(n / 2)
    cs = hand_ok.long().cumsum(-1)
    chosen = torch.argmax((hand_ok & (cs == rank[:, None])).long(), dim=-1)  # [C]
    placement = torch.where(fingers_free, chosen, torch.full_like(chosen, -1))

    bite = torch.full((C,), b0, dtype=dt, device=dev)
    K = int(math.floor((depth - b0) / cfg.deepen_step + 1e-9)) if cfg.deepen else 0
    if K > 0:
        bites = b0 + torch.arange(1, K + 1, dtype=dt, device=dev) * cfg.deepen_step  # [K]
        xl = xmin_slab.gather(1, chosen[:, None])  # [C, 1]
        xr = xmin_slab.gather(1, chosen[:, None] + P)
        ok = (xl >= bites) & (xr >= bites) & (xmin_all[:, None] >= bites - depth) & (xmin_all[:, None] < bites)
        k = torch.where(fingers_free, ok.long().cumprod(-1).sum(-1), 0)  # steps before the first failure
        bite = torch.where(k > 0, bites[(k - 1).clamp(min=0)], bite)
    left = a[chosen] + w  # [C] inner face of the left finger
    right = a[chosen + P]
    bottom = bite - depth

    # Closing region of the chosen placement at the final bite.
    c = c_e
    inside = fingers_free[c] & (x_e > bottom[c]) & (x_e < bite[c]) & (y_e > left[c]) & (y_e < right[c])
    num_closing = torch.zeros(C, dtype=torch.long, device=dev).index_add_(0, c, inside.long())
    num_part = torch.zeros(C, dtype=torch.long, device=dev).index_add_(0, c, (inside & part_mask[p_e]).long())
    ymin = torch.full((C,), math.inf, dtype=dt, device=dev).scatter_reduce_(0, c[inside], y_e[inside], "amin")
    ymax = torch.full((C,), -math.inf, dtype=dt, device=dev).scatter_reduce_(0, c[inside], y_e[inside], "amax")
    width = torch.where(num_closing > 0, ymax - ymin, torch.zeros_like(ymax))

    centre = torch.where(fingers_free, (left + right) / 2, torch.zeros_like(left))
    local_origin = torch.stack([bottom, centre, torch.zeros_like(bottom)], dim=-1)  # [C, 3]
    origins = centre_s.repeat_interleave(O, dim=0) + (rot_c @ local_origin[:, :, None])[..., 0]
    return HandSearch(rot_c, origins, bite, placement, width, num_closing, num_part, palm_free, fingers_free)


def gripper_collision(rotations: Tensor, origins: Tensor, points: Tensor, hand: HandCfg, margin: float = 0.0,
                      chunk_elements: int = 1 << 22) -> Tensor:
    """Whether the finger boxes or the palm box of each hand contain a scene point (strictly inside).

    In the hand frame the fingers are ``0 < x < hand_depth``, ``aperture/2 < |y| < aperture/2 + finger_width``,
    ``|z| < hand_height/2``; the palm is ``-palm_depth < x < 0``, ``|y| < palm_width/2``,
    ``|z| < palm_height/2``; every box grows by ``margin`` on each side.

    Args:
        rotations: ``[G, 3, 3]``; origins: ``[G, 3]`` (``world <- hand``).
        points: ``[N, 3]`` the whole scene cloud.

    Returns:
        ``[G]`` bool, True = collision.
    """
    _check_cloud(points)
    G = rotations.shape[0]
    counts = torch.zeros(G, dtype=torch.long, device=points.device)
    if G == 0 or points.shape[0] == 0:
        return counts > 0
    gi, pi = _radius_pairs(origins, points, hand.bounding_radius + 2 * margin, chunk_elements)
    m, ha = margin, hand.aperture / 2
    for start in range(0, gi.shape[0], chunk_elements // 4):
        g, p = gi[start:start + chunk_elements // 4], pi[start:start + chunk_elements // 4]
        loc = hand_local_points(points, rotations, origins, g, p)
        x, ay, az = loc[:, 0], loc[:, 1].abs(), loc[:, 2].abs()
        finger = (x > -m) & (x < hand.hand_depth + m) & (ay > ha - m) & (ay < ha + hand.finger_width + m) & (
            az < hand.hand_height / 2 + m)
        palm = (x > -hand.palm_depth - m) & (x < m) & (ay < hand.palm_width / 2 + m) & (
            az < hand.palm_height / 2 + m)
        if hand.palm_depth == 0:
            palm = torch.zeros_like(palm)
        counts.index_add_(0, g, (finger | palm).long())
    return counts > 0


def generate_grasps(points: Tensor, normals: Tensor, part_mask: Tensor, hand: HandCfg = HandCfg(),
                    cfg: CandidateCfg = CandidateCfg(), part_name: str = "target",
                    keep_invalid: bool = False) -> Grasps:
    """Grasp candidates on the points of one part, collision-checked against the whole scene.

    Args:
        points: ``[N, 3]`` scene cloud (all objects and the table), metres; sets device and dtype.
        normals: ``[N, 3]`` unit normals, pointing out of the surfaces.
        part_mask: ``[N]`` bool, True on the target part's points.
        hand: hand geometry; cfg: settings.
        part_name: used in error messages.
        keep_invalid: return every hypothesis with its stage masks instead of the valid ones only.

    Returns:
        :class:`Grasps`; empty (``len == 0``) when no hypothesis passes, with ``stage_counts`` saying where
        they failed.

    Raises:
        GraspError: no point of the part.

    Example:
        >>> import torch
        >>> th = torch.rand(400) * 6.283
        >>> pts = torch.stack([0.02 * th.cos(), 0.02 * th.sin(), torch.rand(400) * 0.1], -1)
        >>> nrm = torch.stack([th.cos(), th.sin(), torch.zeros(400)], -1)
        >>> g = generate_grasps(pts, nrm, torch.ones(400, dtype=torch.bool), cfg=CandidateCfg(num_samples=4))
        >>> g.poses.shape[1:]
        torch.Size([4, 4])
    """
    _check_cloud(points, normals)
    if part_mask.shape != points.shape[:1] or part_mask.dtype != torch.bool:
        raise ValueError(f"part_mask must be bool of shape [{points.shape[0]}]")
    if not bool(part_mask.any()):
        raise GraspError(f"no point of part {part_name}")
    samples = sample_part_points(part_mask, cfg.num_samples, cfg.seed)
    frames = local_frames(points, normals, samples, cfg.nn_radius_frames, cfg.chunk_elements)
    rotations = hand_orientations(frames, cfg.num_orientations, cfg.hand_axes)
    hs = search_hands(points, part_mask, samples, rotations, hand, cfg)
    C = hs.bite.shape[0]
    closing_ok = hs.fingers_free & (hs.num_closing > 0)
    support = closing_ok & (hs.num_part >= cfg.min_part_points)
    collide = torch.ones(C, dtype=torch.bool, device=points.device)
    idx = torch.nonzero(support, as_tuple=True)[0]
    collide[idx] = gripper_collision(hs.rotations[idx], hs.origins[idx], points, hand, cfg.collision_margin,
                                     cfg.chunk_elements)
    stages = torch.stack([torch.ones_like(support), hs.palm_free, hs.fingers_free, closing_ok, support,
                          support & ~collide], dim=-1)
    stages = stages.long().cumprod(-1).bool()
    poses = torch.zeros(C, 4, 4, dtype=points.dtype, device=points.device)
    poses[:, :3, :3], poses[:, :3, 3], poses[:, 3, 3] = hs.rotations, hs.origins, 1.0
    O = rotations.shape[1]
    out = Grasps(poses, hs.width, hs.bite, hs.num_closing, hs.num_part, samples.repeat_interleave(O),
                 torch.arange(O, device=points.device).repeat(samples.shape[0]), hs.placement, stages,
                 dict(zip(STAGES, stages.sum(0).tolist(), strict=True)))
    return out if keep_invalid else out.select(out.valid)
