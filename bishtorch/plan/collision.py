"""Collision model for motion planning: link spheres against a Euclidean distance field of the occupancy grid.

World (paper Sec. III-E): voxels that are OCCUPIED or UNKNOWN are obstacles, except those closer than
``2 R_octree`` to a point of the target object (:func:`clear_near_points`). Space outside the grid box is free
(the grid is the workspace; the robot base stands outside it). :class:`DistanceField` stores, per voxel centre,
the distance to the nearest obstacle voxel centre (``scipy.ndimage.distance_transform_edt``) and is read two
ways: :meth:`DistanceField.query` (trilinear, differentiable: the optimiser's cost) and
:meth:`DistanceField.lower_bound` (a guaranteed lower bound of the true centre distance: the validator's
check). Outside the box both use ``sqrt(d_out^2 + D(p_c)^2)`` with ``p_c`` the point clamped to the box of
voxel centres (a lower bound because ``p_c`` is the projection on a convex set holding every obstacle centre).

Robot (:func:`fit_link_spheres`): every URDF collision primitive of every link, in the link frame, becomes
spheres that contain it (the documented fitting rule is in :class:`SphereFitCfg`). A sphere ``(c, r)`` collides
with an obstacle voxel when ``D(c) < r + voxel_radius``; the default ``voxel_radius = sqrt(3) / 2 * R_octree``
(the voxel cube's circumscribed sphere) makes the voxel test conservative.

Table plane (optional, ``plane=`` of :class:`CollisionModel`): the half-space below a fitted plane is an
obstacle tested against each sphere's own *cell* (the piece of the primitive the sphere circumscribes: a box
cell, a cylinder slice or the sphere itself), not against the sphere. The clearance of a convex cell to the
plane is exact in closed form, ``height(centre) - support(n)`` with ``support = sum_i |n . a_i| h_i`` for a box of
half-extents ``h_i`` along axes ``a_i``, ``|n . a| h + r sqrt(1 - (n . a)^2)`` for a cylinder slice and ``r`` for a
sphere, so a fingertip 4 mm above the table is free where its 1 cm sphere would not be. The world clearance of
an element is the smaller of its field clearance and its plane clearance.

Self-collision (simple rule, :class:`CollisionCfg`): only the tool (``link_6``, gripper housing, fingers, camera)
against ``base_link``, ``link_1`` and ``link_2``. Neighbouring links always overlap through their joint spheres;
the forearm (``link_3``) against the tool is left out because their spheres touch at the wrist in ordinary
configurations.
"""

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt
from scipy.spatial.transform import Rotation
from torch import Tensor

from bishtorch.perception.occupancy import FREE, OccupancyGrid
from bishtorch.robot.kinematics import Robot, link_poses
from bishtorch.robot.urdf import DEFAULT_URDF

__all__ = ["CollisionCfg", "CollisionModel", "DistanceField", "LinkSpheres", "Primitive", "SphereFitCfg",
           "clear_near_points", "collision_primitives", "fit_link_spheres", "obstacle_mask"]

TOOL_LINKS = ("link_6", "gripper_base", "finger_left", "finger_right", "camera_optical")
SELF_CHECK_LINKS = ("base_link", "link_1", "link_2")


class Primitive(NamedTuple):
    """One URDF ``<collision>``: ``kind`` in {sphere, cylinder, box}; ``pose [4, 4]`` link <- shape (float64);
    ``size``: ``(r,)``, ``(r, length)`` (axis ``z``) or ``(sx, sy, sz)`` [m]."""

    link: str
    kind: str
    pose: np.ndarray
    size: tuple[float, ...]


def collision_primitives(urdf: str | Path | None = None) -> list[Primitive]:
    """Parse the ``<collision>`` primitives of a URDF (text, path, or default: the packaged robot)."""
    text = urdf if isinstance(urdf, str) and urdf.lstrip().startswith("<") else Path(urdf or DEFAULT_URDF).read_text()
    out = []
    for link in ET.fromstring(text).iter("link"):
        for col in link.iter("collision"):
            o = col.find("origin")
            T = np.eye(4)
            if o is not None:
                T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in o.get("rpy", "0 0 0").split()]).as_matrix()
                T[:3, 3] = [float(v) for v in o.get("xyz", "0 0 0").split()]
            g = col.find("geometry")
            if (s := g.find("sphere")) is not None:
                out.append(Primitive(link.get("name"), "sphere", T, (float(s.get("radius")),)))
            elif (c := g.find("cylinder")) is not None:
                out.append(Primitive(link.get("name"), "cylinder", T, (float(c.get("radius")), float(c.get("length")))))
            elif (b := g.find("box")) is not None:
                out.append(Primitive(link.get("name"), "box", T, tuple(float(v) for v in b.get("size").split())))
            else:
                raise ValueError(f"link {link.get('name')}: only sphere / cylinder / box collisions are supported")
    return out


@dataclass(frozen=True)
class SphereFitCfg:
    """Sphere fitting rule (every sphere contains its share of the primitive, so the union covers it).

    - sphere: itself.
    - cylinder (radius ``r``, length ``L``): ``n = ceil(L / (cylinder_spacing * r))`` spheres centred on the axis at the
      middles of ``n`` equal slices, radius ``sqrt(r^2 + (L / 2n)^2)`` (the slice's circumscribed sphere; at
      most ``sqrt(1 + cylinder_spacing^2 / 4)`` times ``r``).
    - box: the box is cut into ``n_i = ceil(size_i / (box_spacing * min(size)))`` equal cells per axis, one sphere
      per cell circumscribing it (radius = half the cell diagonal).

    Attributes:
        cylinder_spacing: slice length in cylinder radii (smaller: tighter, more spheres).
        box_spacing: cell length in units of the box's smallest side.
    """

    cylinder_spacing: float = 0.75
    box_spacing: float = 1.0


class LinkSpheres(NamedTuple):
    """Robot collision spheres, ``K`` in all, with the cell each one circumscribes (for the plane test).

    Attributes:
        links: ``K`` link names.
        centers: ``[K, 3]`` centres in their link frame [m] (float64).
        radii: ``[K]`` radii [m] (float64).
        axes: ``[K, 3, 3]`` cell axes in the link frame (columns; a cylinder slice's axis is the third).
        half: ``[K, 3]`` cell half-extents along ``axes`` (a cylinder slice: ``(0, 0, half length)``).
        disk: ``[K]`` cylinder-slice radius (0 for other cells).
        ball: ``[K]`` sphere-primitive radius (0 for other cells).
    """

    links: tuple[str, ...]
    centers: Tensor
    radii: Tensor
    axes: Tensor | None = None
    half: Tensor | None = None
    disk: Tensor | None = None
    ball: Tensor | None = None


def _cell_support(axes: Tensor, half: Tensor, disk: Tensor, ball: Tensor, n: Tensor) -> Tensor:
    """Support ``max_x n . (x - centre)`` of the cells along unit directions ``n [..., K, 3]`` given in the
    cells' parent frame (``axes [..., K, 3, 3]`` columns = cell axes in that frame) -> ``[..., K]``."""
    m = (axes.transpose(-1, -2) @ n[..., None]).squeeze(-1)  # [..., K, 3] n in cell coordinates
    return (m.abs() * half).sum(-1) + disk * m[..., :2].norm(dim=-1) + ball  # |m_xy| = sqrt(1 - m_z^2)


def fit_link_spheres(urdf: str | Path | None = None, cfg: SphereFitCfg = SphereFitCfg()) -> LinkSpheres:
    """Spheres covering every collision primitive of the URDF (rule: :class:`SphereFitCfg`)."""
    links, centers, radii, half, disk, ball, rots = [], [], [], [], [], [], []
    for p in collision_primitives(urdf):
        if p.kind == "sphere":
            local, rad = np.zeros((1, 3)), np.array([p.size[0]])
            h, dk, bl = np.zeros((1, 3)), np.zeros(1), rad.copy()
        elif p.kind == "cylinder":
            r, L = p.size
            n = max(1, math.ceil(L / (cfg.cylinder_spacing * r) - 1e-9))
            z = -L / 2 + (np.arange(n) + 0.5) * L / n
            local = np.stack([np.zeros(n), np.zeros(n), z], 1)
            rad = np.full(n, math.hypot(r, L / (2 * n)))
            h, dk, bl = np.tile([0.0, 0.0, L / (2 * n)], (n, 1)), np.full(n, r), np.zeros(n)
        else:
            size = np.array(p.size)
            n = np.maximum(1, np.ceil(size / (cfg.box_spacing * size.min()) - 1e-9)).astype(int)
            cell = size / n
            axes = [-size[a] / 2 + (np.arange(n[a]) + 0.5) * cell[a] for a in range(3)]
            local = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
            rad = np.full(local.shape[0], 0.5 * float(np.linalg.norm(cell)))
            h, dk, bl = np.tile(cell / 2, (len(rad), 1)), np.zeros(len(rad)), np.zeros(len(rad))
        centers.append(local @ p.pose[:3, :3].T + p.pose[:3, 3])
        radii.append(rad)
        half.append(h), disk.append(dk), ball.append(bl), rots.append(np.repeat(p.pose[None, :3, :3], len(rad), 0))
        links += [p.link] * len(rad)
    cat = [torch.from_numpy(np.concatenate(v)) for v in (centers, radii, rots, half, disk, ball)]
    return LinkSpheres(tuple(links), *cat)


def obstacle_mask(grid: OccupancyGrid) -> Tensor:
    """``[X, Y, Z]`` bool: OCCUPIED or UNKNOWN voxels (the paper's collision world)."""
    return grid.states() != FREE


def clear_near_points(mask: Tensor, lo, resolution: float, points: Tensor, radius: float) -> Tensor:
    """Remove obstacle voxels whose centre is closer than ``radius`` to one of ``points`` (paper: ``2 R_octree``
    around the target object, so the grasp itself is not a collision).

    Args:
        mask: ``[X, Y, Z]`` bool obstacle voxels.
        lo: ``(3,)`` grid lower corner [m].
        resolution: voxel edge [m].
        points: ``[P, 3]`` target points (grid frame).
        radius: clearing radius [m].

    Returns:
        A new ``[X, Y, Z]`` bool mask.
    """
    out = mask.clone()
    if points.numel() == 0:
        return out
    dev = mask.device
    pts = points.to(device=dev, dtype=torch.float64).reshape(-1, 3)
    lo_t = torch.as_tensor(lo, dtype=torch.float64, device=dev)
    n = torch.tensor(mask.shape, device=dev)
    k = math.ceil(radius / resolution + 0.5)
    r = torch.arange(-k, k + 1, device=dev)
    offs = torch.stack(torch.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)  # [O, 3]
    base = torch.floor((pts - lo_t) / resolution).long()  # [P, 3]
    flat = out.view(-1)
    chunk = max(1, (1 << 21) // offs.shape[0])
    for s in range(0, pts.shape[0], chunk):
        ijk = base[s:s + chunk, None] + offs  # [p, O, 3]
        c = lo_t + (ijk.double() + 0.5) * resolution
        near = ((c - pts[s:s + chunk, None]).norm(dim=-1) < radius) & ((ijk >= 0) & (ijk < n)).all(-1)
        ijk = ijk[near]
        flat[(ijk[:, 0] * n[1] + ijk[:, 1]) * n[2] + ijk[:, 2]] = False
    return out


class DistanceField:
    """Distance [m] from each voxel centre to the nearest obstacle voxel centre, with point lookups.

    Attributes:
        dist: ``[X, Y, Z]`` distances (0 on obstacles; ``empty_distance`` everywhere when there is none).
        lo: ``[3]`` grid lower corner; resolution: voxel edge [m].
    """

    def __init__(self, dist: Tensor, lo, resolution: float):
        self.dist = dist
        self.lo = torch.as_tensor(lo, dtype=dist.dtype, device=dist.device)
        self.resolution = float(resolution)
        self._n = torch.tensor(dist.shape, device=dist.device)

    @classmethod
    def from_mask(cls, mask: Tensor, lo, resolution: float, dtype=torch.float32,
                  empty_distance: float = 10.0) -> "DistanceField":
        """Euclidean distance transform of ``mask [X, Y, Z]`` (bool obstacles), on the mask's device."""
        m = mask.detach().cpu().numpy().astype(bool)
        d = distance_transform_edt(~m, sampling=resolution) if m.any() else np.full(m.shape, empty_distance)
        return cls(torch.as_tensor(d, dtype=dtype, device=mask.device), lo, resolution)

    @classmethod
    def from_grid(cls, grid: OccupancyGrid, clear_points: Tensor | None = None, clear_radius: float | None = None,
                  dtype=torch.float32) -> "DistanceField":
        """Obstacles of ``grid`` (:func:`obstacle_mask`), minus the voxels within ``clear_radius`` (default
        ``2 R_octree``) of ``clear_points [P, 3]``."""
        mask = obstacle_mask(grid)
        res = grid.cfg.resolution
        if clear_points is not None:
            radius = 2 * res if clear_radius is None else clear_radius
            mask = clear_near_points(mask, grid.cfg.lo, res, clear_points, radius)
        return cls.from_mask(mask, grid.cfg.lo, res, dtype)

    def _cells(self, points: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Clamped cells: ``(flat index of the lower corner [P], fraction f [P, 3] in [0, 1], d_out [P])``."""
        p = points.reshape(-1, 3).to(self.dist.dtype)
        u = (p - self.lo) / self.resolution - 0.5  # continuous index, voxel centres at integers
        uc = torch.minimum(torch.maximum(u, torch.zeros_like(u)), (self._n - 1).to(p.dtype))
        d_out = ((u - uc) * self.resolution).norm(dim=-1)
        i0 = torch.minimum(uc.detach().floor().long(), (self._n - 2).clamp(min=0))
        f = uc - i0.to(p.dtype)
        flat = (i0[:, 0] * self._n[1] + i0[:, 1]) * self._n[2] + i0[:, 2]
        return flat, f, d_out

    def _corner_values(self, flat: Tensor) -> Tensor:
        """``[P]`` lower-corner flat indices -> ``[P, 8]`` field values, corner ``c`` = bits ``(c>>2, c>>1, c) & 1``
        along ``(x, y, z)`` (a size-1 axis repeats its only voxel)."""
        nx, ny, nz = self.dist.shape
        sx, sy, sz = (ny * nz if nx > 1 else 0), (nz if ny > 1 else 0), (1 if nz > 1 else 0)
        offs = [(c >> 2 & 1) * sx + (c >> 1 & 1) * sy + (c & 1) * sz for c in range(8)]
        offs = torch.tensor(offs, device=flat.device)
        return self.dist.reshape(-1)[flat[:, None] + offs]

    @staticmethod
    def _outside(v: Tensor, d_out: Tensor) -> Tensor:
        out = d_out > 0
        s = torch.where(out, d_out ** 2 + v ** 2, torch.ones_like(v))  # no sqrt(0) in the unused branch's gradient
        return torch.where(out, torch.sqrt(s), v)

    def query(self, points: Tensor) -> Tensor:
        """Trilinear distance at ``points [*, 3]`` -> ``[*]`` (differentiable; exact at voxel centres)."""
        flat, f, d_out = self._cells(points)
        v = self._corner_values(flat).to(f.dtype)  # [P, 8]
        fx, fy, fz = f.unbind(-1)
        v = v[:, :4] + fx[:, None] * (v[:, 4:] - v[:, :4])  # along x -> [P, 4]
        v = v[:, :2] + fy[:, None] * (v[:, 2:] - v[:, :2])  # along y -> [P, 2]
        v = v[:, 0] + fz * (v[:, 1] - v[:, 0])  # along z -> [P]
        return self._outside(v, d_out).reshape(points.shape[:-1])

    @torch.no_grad()
    def lower_bound(self, points: Tensor) -> Tensor:
        """``[*, 3]`` -> ``[*]`` lower bound of the distance to the nearest obstacle centre: the field is
        1-Lipschitz, so ``max_i (D(x_i) - |p_c - x_i|)`` over the 8 corners bounds ``D(p_c)`` from below."""
        flat, f, d_out = self._cells(points)
        bits = torch.tensor([[c >> 2 & 1, c >> 1 & 1, c & 1] for c in range(8)], dtype=f.dtype, device=f.device)
        gap = ((f[:, None] - bits) * self.resolution).norm(dim=-1)  # [P, 8] |p_c - x_i|
        lb = (self._corner_values(flat).to(f.dtype) - gap).amax(-1).clamp(min=0)
        return self._outside(lb, d_out).reshape(points.shape[:-1])


@dataclass(frozen=True)
class CollisionCfg:
    """Collision settings.

    Attributes:
        margin: hinge margin of the optimisation cost [m] (the validator uses no margin).
        voxel_radius: obstacle voxel radius added to each sphere; ``None`` = ``sqrt(3) / 2 * resolution``.
        opening: gripper opening during the motion [m] (default: fully open).
        self_collision: check the tool against ``base_link`` / ``link_1`` / ``link_2`` (module docstring).
        chunk: configurations per FK call in :meth:`CollisionModel.in_collision`.
    """

    margin: float = 0.02
    voxel_radius: float | None = None
    opening: float = 0.08
    self_collision: bool = True
    chunk: int = 4096


class CollisionModel:
    """Robot spheres + world field (+ an optional table plane): batched collision cost and check on joint
    configurations.

    Args:
        robot: the arm (its dtype / device are used).
        field: the world's obstacle voxels.
        cfg: settings.
        spheres: default :func:`fit_link_spheres` of the robot's URDF.
        plane: ``[4]`` ``(a, b, c, d)`` with unit normal ``(a, b, c)``: the half-space ``a x + b y + c z + d < 0``
            is an obstacle, tested exactly against each sphere's cell (module docstring); ``None``: no plane.
        plane_xy: ``(lo [2], hi [2])``: the plane is an obstacle only above this ``x, y`` rectangle (the table;
            the robot's base stands beside it). An element's plane clearance is then ``max(plane clearance,
            x-y distance of its centre to the rectangle - radius)``, both lower bounds of its distance to the
            obstacle. ``None``: the plane is unbounded.
    """

    def __init__(self, robot: Robot, field: DistanceField, cfg: CollisionCfg = CollisionCfg(),
                 spheres: LinkSpheres | None = None, plane: Tensor | None = None, plane_xy: tuple | None = None):
        self.robot, self.field, self.cfg = robot, field, cfg
        spheres = spheres or fit_link_spheres(robot.urdf_text)
        dt, dev = robot.dtype, robot.device
        self.links = spheres.links
        self.frame_index = torch.tensor([robot.frames.index(n) for n in spheres.links], device=dev)
        self.centers = spheres.centers.to(dtype=dt, device=dev)
        self.radii = spheres.radii.to(dtype=dt, device=dev)
        self.plane = None if plane is None else torch.as_tensor(plane).to(dtype=dt, device=dev).flatten()
        self.plane_xy = None
        if self.plane is not None:
            if self.plane.numel() != 4 or spheres.axes is None:
                raise ValueError("plane must be [4] (a, b, c, d) and the spheres must carry their cells")
            self.plane = self.plane / self.plane[:3].norm()
            if plane_xy is not None:
                self.plane_xy = tuple(torch.as_tensor(v).to(dtype=dt, device=dev).flatten()[:2] for v in plane_xy)
            self.cell_axes, self.cell_half, self.cell_disk, self.cell_ball = (
                t.to(dtype=dt, device=dev) for t in (spheres.axes, spheres.half, spheres.disk, spheres.ball))
        self.voxel_radius = (math.sqrt(3) / 2 * field.resolution) if cfg.voxel_radius is None else cfg.voxel_radius
        tool = torch.tensor([n in TOOL_LINKS for n in spheres.links], device=dev)
        other = torch.tensor([n in SELF_CHECK_LINKS for n in spheres.links], device=dev)
        self._pairs = torch.nonzero(tool[:, None] & other[None]).T  # [2, Q]

    def _poses(self, q: Tensor) -> Tensor:
        """``q [N, 6]`` -> ``[N, K, 4, 4]`` poses of each sphere's link in the base frame."""
        return link_poses(self.robot, q, self.cfg.opening)[:, self.frame_index]

    def _centers(self, T: Tensor) -> Tensor:
        return (T[..., :3, :3] @ self.centers[:, :, None]).squeeze(-1) + T[..., :3, 3]

    def sphere_centers(self, q: Tensor) -> Tensor:
        """``q [N, 6]`` -> ``[N, K, 3]`` sphere centres in the base frame (differentiable)."""
        return self._centers(self._poses(q))

    def plane_clearance(self, T: Tensor, c: Tensor) -> Tensor:
        """Exact clearance ``[N, K]`` of each sphere's cell above the plane (negative: below it), from the link
        poses ``T [N, K, 4, 4]`` and the centres ``c [N, K, 3]`` (differentiable)."""
        n, d = self.plane[:3], self.plane[3]
        axes = T[..., :3, :3] @ self.cell_axes                                  # [N, K, 3, 3] cell axes, base
        support = _cell_support(axes, self.cell_half, self.cell_disk, self.cell_ball, n.expand(c.shape))
        clear = c @ n + d - support
        if self.plane_xy is not None:
            lo, hi = self.plane_xy
            out = torch.maximum(lo - c[..., :2], c[..., :2] - hi).clamp(min=0)  # [N, K, 2]
            clear = torch.maximum(clear, out.norm(dim=-1) - self.radii)
        return clear

    def _world_parts(self, T: Tensor, c: Tensor, exact: bool) -> tuple[Tensor, Tensor | None]:
        """``(field clearance [N, K], plane clearance [N, K] or None)``."""
        d = self.field.lower_bound(c) if exact else self.field.query(c)
        return d.to(c.dtype) - self.radii - self.voxel_radius, (
            None if self.plane is None else self.plane_clearance(T, c))

    def _world(self, T: Tensor, c: Tensor, exact: bool) -> Tensor:
        field_, plane = self._world_parts(T, c, exact)
        return field_ if plane is None else torch.minimum(field_, plane)

    def _self_clearance(self, c: Tensor) -> Tensor:
        """``[N, K, 3]`` -> ``[N, Q]`` clearance of the self-collision pairs [m]."""
        a, b = self._pairs
        return (c[:, a] - c[:, b]).norm(dim=-1) - self.radii[a] - self.radii[b]

    def clearance(self, q: Tensor, exact: bool = False) -> tuple[Tensor, Tensor]:
        """``q [N, 6]`` -> ``(world [N, K], self [N, Q])`` clearances [m] (negative: penetration); ``exact``
        uses the field's lower bound (the validator) instead of the trilinear value (the cost)."""
        T = self._poses(q)
        c = self._centers(T)
        selfc = self._self_clearance(c) if self.cfg.self_collision else c.new_zeros(c.shape[0], 0)
        return self._world(T, c, exact), selfc

    def collision_cost(self, q: Tensor, margin: float | None = None) -> Tensor:
        """``q [B, W, 6]`` -> ``[B, W]`` sum over spheres of ``relu(margin - clearance)^2`` (differentiable; the
        field and the plane terms are summed separately)."""
        m = self.cfg.margin if margin is None else margin
        T = self._poses(q.reshape(-1, 6))
        c = self._centers(T)  # [N, K, 3]
        r = (self.radii + self.voxel_radius).expand(c.shape[:2])
        with torch.no_grad():  # only spheres within the margin get a differentiable lookup
            near = self.field.query(c) - r < m
        world = torch.zeros(c.shape[0], dtype=c.dtype, device=c.device)
        if bool(near.any()):
            pen = torch.relu(m - (self.field.query(c[near]).to(c.dtype) - r[near])).pow(2)
            world = world.index_add(0, torch.nonzero(near)[:, 0], pen)
        if self.plane is not None:
            world = world + torch.relu(m - self.plane_clearance(T, c)).pow(2).sum(-1)
        if self.cfg.self_collision and self._pairs.shape[1]:
            with torch.no_grad():
                close = self._self_clearance(c) < m  # [N, Q]
            if bool(close.any()):
                n, k = torch.nonzero(close).T
                a, b = self._pairs[:, k]
                d = (c[n, a] - c[n, b]).norm(dim=-1) - self.radii[a] - self.radii[b]
                world = world.index_add(0, n, torch.relu(m - d).pow(2))
        return world.reshape(q.shape[:-1])

    @torch.no_grad()
    def _exact(self, q: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Tensor | None]:
        """``q [N, 6]`` -> ``(field clearance [N, K], self [N, Q], centres [N, K, 3], plane clearance [N, K],
        link rotations [N, K, 3, 3])`` with the field's lower bound, chunked by ``cfg.chunk`` configurations; the
        last two are ``None`` without a plane."""
        flat = q.reshape(-1, 6).to(dtype=self.robot.dtype, device=self.robot.device)
        K, planar = len(self.links), self.plane is not None
        parts = [] if flat.shape[0] else [(
            flat.new_zeros(0, K), flat.new_zeros(0, self._pairs.shape[1] if self.cfg.self_collision else 0),
            flat.new_zeros(0, K, 3), flat.new_zeros(0, K), flat.new_zeros(0, K, 3, 3))[:5 if planar else 3]]
        for s in range(0, flat.shape[0], self.cfg.chunk):
            T = self._poses(flat[s:s + self.cfg.chunk])
            c = self._centers(T)
            selfc = self._self_clearance(c) if self.cfg.self_collision else c.new_zeros(c.shape[0], 0)
            field_, plane = self._world_parts(T, c, exact=True)
            parts.append((field_, selfc, c, plane, T[..., :3, :3]) if planar else (field_, selfc, c))
        out = tuple(torch.cat(t) for t in zip(*parts, strict=True))
        return out if planar else (*out, None, None)

    def exact_clearance(self, q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``q [N, 6]`` -> ``(world [N, K], self [N, Q], centres [N, K, 3])`` with the field's lower bound (the
        validator's quantities), chunked by ``cfg.chunk`` configurations."""
        field_, selfc, c, plane, _ = self._exact(q)
        return (field_ if plane is None else torch.minimum(field_, plane)), selfc, c

    @torch.no_grad()
    def in_collision(self, q: Tensor) -> Tensor:
        """``q [..., 6]`` -> ``[...]`` bool: some sphere within a voxel (conservative lower-bound test), some cell
        below the plane, or a self-collision pair overlapping. Joint limits are not checked here."""
        world, selfc, _ = self.exact_clearance(q)
        hit = (world < 0).any(-1) | (selfc < 0).any(-1)
        return hit.reshape(q.shape[:-1]).to(q.device)

    @torch.no_grad()
    def segment_in_collision(self, q: Tensor, arc_factor: float = 1.01) -> Tensor:
        """Swept check of the polyline ``q [M, 6]`` -> ``[M - 1]`` bool per segment ``k -> k + 1``.

        Clearances are 1-Lipschitz in the motion of the element's points, so an element whose points travel
        paths of length at most ``L`` stays free when ``clear_k + clear_{k+1} >= L`` (every point of the path is
        within ``s`` of one end and ``L - s`` of the other). For a sphere against the field the points' travel
        is the centre's; against the plane, a cell point at most ``r`` from the centre also turns with its
        link: ``L <= |dc| + ||dR||_F r / sqrt(2)`` (``||dR||_2 = 2 sin(theta / 2) = ||dR||_F / sqrt(2)``). ``L``
        is ``arc_factor`` times these chords (for joint steps of about a degree the arc exceeds the chord by
        ~1e-4 relative). Self pairs use ``L_a + L_b`` of the centres. Endpoints themselves must be free.
        """
        field_, selfc, c, plane, R = self._exact(q)
        world = field_ if plane is None else torch.minimum(field_, plane)
        move = arc_factor * (c[1:] - c[:-1]).norm(dim=-1)  # [M-1, K]
        bad = (world[1:] < 0).any(-1) | (world[:-1] < 0).any(-1) | ((field_[1:] + field_[:-1]) < move).any(-1)
        if plane is not None:
            turn = (R[1:] - R[:-1]).flatten(-2).norm(dim=-1) / math.sqrt(2)  # [M-1, K]
            bad |= ((plane[1:] + plane[:-1]) < move + arc_factor * turn * self.radii).any(-1)
        if selfc.shape[1]:
            a, b = self._pairs
            bad |= (selfc[1:] < 0).any(-1) | (selfc[:-1] < 0).any(-1)
            bad |= ((selfc[1:] + selfc[:-1]) < move[:, a] + move[:, b]).any(-1)
        return bad
