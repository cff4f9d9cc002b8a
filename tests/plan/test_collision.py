"""Collision model: spheres cover the URDF primitives, the distance field equals brute force, clearing, and the
batched sphere check equals its loop twin (and never misses a brute-force collision)."""

import math

import numpy as np
import pytest
import torch

from bishtorch._reference.plan import (
    distance_field_naive,
    field_lower_bound_naive,
    field_query_naive,
    in_collision_naive,
    plane_clearance_naive,
    primitive_lowest_naive,
)
from bishtorch.perception.occupancy import FREE, OCCUPIED, UNKNOWN
from bishtorch.plan.collision import (
    CollisionCfg,
    CollisionModel,
    DistanceField,
    clear_near_points,
    collision_primitives,
    fit_link_spheres,
    obstacle_mask,
)
from bishtorch.plan.ik import IKCfg, sample_configurations, solve_ik
from bishtorch.plan.validate import densify
from bishtorch.robot.kinematics import Robot
from bishtorch.testing.scenes.plan import Q_SCAN_END, box_grid, down_pose, model_for


@pytest.fixture(scope="module")
def robot64():
    return Robot.load(dtype=torch.float64)


def _sample_primitive(p, n, rng):
    """``[n, 3]`` points inside primitive ``p`` (half of them on its surface), in the link frame."""
    if p.kind == "sphere":
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = p.size[0] * np.where(np.arange(n) % 2 == 0, 1.0, rng.random(n) ** (1 / 3))
        local = d * r[:, None]
    elif p.kind == "cylinder":
        r, L = p.size
        a = rng.random(n) * 2 * math.pi
        rad = r * np.where(np.arange(n) % 2 == 0, 1.0, np.sqrt(rng.random(n)))
        z = (rng.random(n) - 0.5) * L
        z[::4] = np.sign(z[::4]) * L / 2  # end caps
        local = np.stack([rad * np.cos(a), rad * np.sin(a), z], 1)
    else:
        size = np.array(p.size)
        local = (rng.random((n, 3)) - 0.5) * size
        face = rng.integers(0, 3, n)
        on = np.arange(n) % 2 == 0
        local[on, face[on]] = np.sign(local[on, face[on]]) * size[face[on]] / 2
    return local @ p.pose[:3, :3].T + p.pose[:3, 3]


class TestLinkSpheres:
    def test_spheres_cover_primitives(self):
        rng = np.random.default_rng(0)
        spheres = fit_link_spheres()
        prims = collision_primitives()
        assert {p.link for p in prims} == set(spheres.links)
        assert {"finger_left", "finger_right", "gripper_base", "camera_optical"} <= set(spheres.links)
        for p in prims:
            pts = _sample_primitive(p, 2000, rng)
            sel = [i for i, n in enumerate(spheres.links) if n == p.link]
            c, r = spheres.centers[sel].numpy(), spheres.radii[sel].numpy()
            d = np.linalg.norm(pts[:, None] - c[None], axis=-1) - r[None]  # [n, k]
            assert d.min(1).max() <= 1e-9, f"{p.link} {p.kind} not covered"

    def test_fit_is_tight(self):
        """No sphere radius exceeds its primitive's half diagonal (the rule inflates, but not wildly)."""
        spheres = fit_link_spheres()
        for p in collision_primitives():
            sel = [i for i, n in enumerate(spheres.links) if n == p.link]
            half = (p.size[0] if p.kind == "sphere" else math.hypot(p.size[0], p.size[1] / 2) if p.kind == "cylinder"
                    else 0.5 * float(np.linalg.norm(p.size)))
            assert float(spheres.radii[sel].max()) <= half + 1e-9


def _tiny_mask(seed=0, shape=(6, 5, 4), p=0.15):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(shape, generator=g) < p


class TestDistanceField:
    LO, RES = (0.1, -0.2, 0.0), 0.05

    def test_matches_brute_force(self):
        for seed in range(3):
            mask = _tiny_mask(seed)
            f = DistanceField.from_mask(mask, self.LO, self.RES, dtype=torch.float64)
            torch.testing.assert_close(f.dist, distance_field_naive(mask, self.LO, self.RES), atol=1e-12, rtol=0)

    def test_empty(self):
        f = DistanceField.from_mask(torch.zeros(3, 3, 3, dtype=torch.bool), self.LO, self.RES)
        assert bool((f.dist == 10.0).all())

    def test_query_matches_reference(self):
        mask = _tiny_mask(1)
        f = DistanceField.from_mask(mask, self.LO, self.RES, dtype=torch.float64)
        g = torch.Generator().manual_seed(2)
        span = torch.tensor(mask.shape, dtype=torch.float64) * self.RES
        lo = torch.tensor(self.LO, dtype=torch.float64)
        pts = lo + (torch.rand(200, 3, generator=g, dtype=torch.float64) * 1.4 - 0.2) * span  # some outside
        # 1e-10: the kernel lerps axis by axis, the twin sums the eight weighted corners
        torch.testing.assert_close(f.query(pts), field_query_naive(f.dist, self.LO, self.RES, pts), atol=1e-10, rtol=0)
        torch.testing.assert_close(f.lower_bound(pts), field_lower_bound_naive(f.dist, self.LO, self.RES, pts),
                                   atol=1e-12, rtol=0)
        # at voxel centres both equal the field
        ijk = torch.tensor(np.indices(mask.shape).reshape(3, -1).T, dtype=torch.float64)
        centres = torch.tensor(self.LO, dtype=torch.float64) + (ijk + 0.5) * self.RES
        torch.testing.assert_close(f.query(centres), f.dist.reshape(-1), atol=1e-12, rtol=0)
        torch.testing.assert_close(f.lower_bound(centres), f.dist.reshape(-1), atol=1e-12, rtol=0)

    def test_lower_bound_is_a_lower_bound(self):
        mask = _tiny_mask(3)
        f = DistanceField.from_mask(mask, self.LO, self.RES, dtype=torch.float64)
        g = torch.Generator().manual_seed(4)
        span = torch.tensor(mask.shape, dtype=torch.float64) * self.RES
        lo = torch.tensor(self.LO, dtype=torch.float64)
        pts = lo + (torch.rand(3000, 3, generator=g, dtype=torch.float64) * 1.6 - 0.3) * span
        obst = torch.tensor(self.LO, dtype=torch.float64) + (torch.nonzero(mask).double() + 0.5) * self.RES
        true = torch.cdist(pts, obst).min(1).values
        lb = f.lower_bound(pts)
        assert bool((lb <= true + 1e-12).all())
        assert float((true - lb).max()) < math.sqrt(3) * self.RES  # and not far below

    def test_gradcheck(self):
        mask = _tiny_mask(5)
        f = DistanceField.from_mask(mask, self.LO, self.RES, dtype=torch.float64)
        # points away from cell boundaries (the trilinear field is only piecewise smooth)
        pts = torch.tensor([[0.163, -0.118, 0.061], [0.251, 0.012, 0.139], [0.52, 0.3, 0.3]], dtype=torch.float64)
        assert torch.autograd.gradcheck(f.query, (pts.requires_grad_(),))


class TestWorld:
    def test_obstacle_mask(self):
        g = box_grid([((0.9, -0.1, 0.1), (1.0, 0.0, 0.2))], unknown=[((0.6, 0.3, 0.3), (0.7, 0.4, 0.4))])
        st, m = g.states(), obstacle_mask(g)
        assert {int(v) for v in st.unique()} == {UNKNOWN, FREE, OCCUPIED}
        assert torch.equal(m, st != FREE)

    def test_clear_near_points(self):
        g = box_grid([((0.8, -0.2, 0.0), (1.1, 0.1, 0.3))], resolution=0.04)
        mask = obstacle_mask(g)
        pts = torch.tensor([[0.95, -0.05, 0.15], [0.8, 0.1, 0.02], [2.0, 2.0, 2.0]], dtype=torch.float64)
        radius = 2 * g.cfg.resolution
        out = clear_near_points(mask, g.cfg.lo, g.cfg.resolution, pts, radius)
        near = (torch.cdist(g.centers().reshape(-1, 3), pts).min(1).values < radius).reshape(mask.shape)
        assert torch.equal(out, mask & ~near)
        assert int((mask & near).sum()) > 0 and torch.equal(mask, obstacle_mask(g))  # input untouched
        f0 = DistanceField.from_grid(g, dtype=torch.float64)
        f1 = DistanceField.from_grid(g, clear_points=pts[:1], dtype=torch.float64)  # default radius 2 R_octree
        left = g.centers()[obstacle_mask(g) & ~near].reshape(-1, 3)
        assert float(torch.cdist(pts[:1], left).min()) >= radius
        assert float(f0.lower_bound(pts[:1])[0]) == 0.0 and float(f1.lower_bound(pts[:1])[0]) > 0.5 * radius


@pytest.fixture(scope="module")
def scene(robot64):
    grid = box_grid([((0.75, -0.35, 0.0), (1.0, -0.15, 0.5))], resolution=0.05)
    return model_for(robot64, grid), obstacle_mask(grid)


class TestCollisionModel:
    def _configs(self, robot):
        q = sample_configurations(robot, 6, seed=1)
        return torch.cat([torch.tensor([Q_SCAN_END], dtype=torch.float64), q])

    def test_matches_reference(self, robot64, scene):
        model, mask = scene
        q = self._configs(robot64)
        fast = model.in_collision(q)
        assert torch.equal(fast, in_collision_naive(model, q))
        exact = in_collision_naive(model, q, exact=True, mask=mask)
        assert bool((fast | ~exact).all())  # conservative: never misses a brute-force collision
        assert not bool(fast[0]) and bool(fast.any())

    def test_sphere_centres_match_fk(self, robot64, scene):
        model, _ = scene
        q = self._configs(robot64)
        c = model.sphere_centers(q)
        fk = robot64.forward(q, opening=model.cfg.opening)
        for k in (0, 20, len(model.links) - 1):
            T = fk[model.links[k]]
            torch.testing.assert_close(c[:, k], (T[:, :3, :3] @ model.centers[k] + T[:, :3, 3]), atol=1e-12, rtol=0)

    def test_cost(self, robot64, scene):
        model, _ = scene
        q = self._configs(robot64).reshape(1, 7, 6).repeat(2, 1, 1).requires_grad_(True)
        cost = model.collision_cost(q)
        assert cost.shape == (2, 7)
        world, selfc = model.clearance(q.detach().reshape(-1, 6))
        m = model.cfg.margin
        ref = torch.relu(m - world).pow(2).sum(-1) + torch.relu(m - selfc).pow(2).sum(-1)
        torch.testing.assert_close(cost.reshape(-1), ref, atol=1e-12, rtol=0)
        (g,) = torch.autograd.grad(cost.sum(), q)
        assert bool(torch.isfinite(g).all()) and float(g.abs().sum()) > 0
        hit = model.in_collision(q.detach()[0])
        assert bool((cost.detach()[0][hit] > 0).all())

    def test_self_collision_rule(self, robot64):
        empty = DistanceField.from_mask(torch.zeros(2, 2, 2, dtype=torch.bool), (5.0, 5.0, 5.0), 0.1)
        on = CollisionModel(robot64, empty, CollisionCfg(self_collision=True))
        off = CollisionModel(robot64, empty, CollisionCfg(self_collision=False))
        q = torch.tensor([Q_SCAN_END, [0.0, 0.3, -1.9, 0.0, -1.0, 0.0]], dtype=torch.float64)
        assert not bool(on.in_collision(q).any())
        qs = sample_configurations(robot64, 300, seed=2)
        _, selfc = on.clearance(qs, exact=True)
        hit = (selfc < 0).any(-1)
        assert 0 < int(hit.sum()) < 300
        assert torch.equal(on.in_collision(qs), hit) and not bool(off.in_collision(qs).any())
        # the pairs are tool spheres against base_link / link_1 / link_2 only
        a, b = on._pairs
        assert {on.links[i] for i in b.tolist()} == {"base_link", "link_1", "link_2"}
        assert "link_3" not in {on.links[i] for i in a.tolist()}


class TestTablePlane:
    """The table as an exact plane against each sphere's cell (box cells, cylinder slices, spheres)."""

    EMPTY = DistanceField.from_mask(torch.zeros(2, 2, 2, dtype=torch.bool), (5.0, 5.0, 5.0), 0.1, torch.float64)
    TABLE_XY = ((0.55, -0.5), (1.35, 0.5))

    def _model(self, robot, plane, xy=TABLE_XY):
        return CollisionModel(robot, self.EMPTY, CollisionCfg(), plane=torch.tensor(plane, dtype=torch.float64),
                              plane_xy=xy)

    def _down(self, robot, z: float) -> torch.Tensor:
        """A configuration with the grasp frame at ``z`` above the table, approaching straight down."""
        ik = solve_ik(robot, down_pose((0.95, 0.05, z))[None], IKCfg(num_seeds=16),
                      q_ref=torch.tensor(Q_SCAN_END, dtype=torch.float64))
        assert bool(ik.reachable[0])
        return ik.best[0]

    def test_matches_twin(self, robot64):
        n = torch.tensor([0.05, -0.03, 1.0], dtype=torch.float64)
        n = n / n.norm()
        model = self._model(robot64, [*n.tolist(), -0.02])
        q = torch.cat([torch.tensor([Q_SCAN_END], dtype=torch.float64), sample_configurations(robot64, 4, seed=3),
                       self._down(robot64, 0.03)[None]])
        T = model._poses(q)
        fast = model.plane_clearance(T, model._centers(T))
        ref = torch.tensor([plane_clearance_naive(model, qi) for qi in q.tolist()], dtype=torch.float64)
        torch.testing.assert_close(fast, ref, atol=1e-6, rtol=0)
        assert torch.equal(model.in_collision(q), in_collision_naive(model, q))

    def test_cells_are_the_primitives(self, robot64):
        """Without the rectangle, the lowest cell of a link is the lowest point of its primitives (cells
        partition them), so the plane test is exact, not an over-approximation."""
        plane = [0.0, 0.0, 1.0, 0.0]
        model = self._model(robot64, plane, xy=None)
        prims = collision_primitives(robot64.urdf_text)
        for qi in [Q_SCAN_END, self._down(robot64, 0.03).tolist()]:
            T = model._poses(torch.tensor([qi], dtype=torch.float64))
            cells = model.plane_clearance(T, model._centers(T))[0]
            lowest = primitive_lowest_naive(robot64, qi, plane, model.cfg.opening)
            for link in {p.link for p in prims}:
                mine = torch.tensor([k for k, n in enumerate(model.links) if n == link])
                ref = min(v for v, p in zip(lowest, prims, strict=True) if p.link == link)
                assert abs(float(cells[mine].min()) - ref) < 1e-6, link

    def test_fingertips_close_to_the_table(self, robot64):
        """Fingertips 2 mm above the table: free for the cells, in collision for their spheres."""
        q = self._down(robot64, 0.032)
        prims = collision_primitives(robot64.urdf_text)
        lowest = min(v for v, p in zip(primitive_lowest_naive(robot64, q.tolist(), [0, 0, 1.0, 0], 0.08), prims,
                                       strict=True) if p.link.startswith("finger"))
        model = self._model(robot64, [0.0, 0.0, 1.0, 2e-3 - lowest])  # table 2 mm below the lowest point
        assert not bool(model.in_collision(q[None])[0])
        c = model.sphere_centers(q[None])[0]
        assert float((c[:, 2] + model.plane[3] - model.radii).min()) < 0  # the sphere test would collide
        below = self._model(robot64, [0.0, 0.0, 1.0, -2e-3 - lowest])  # 2 mm into the table
        assert bool(below.in_collision(q[None])[0])

    def test_bad_plane(self, robot64):
        with pytest.raises(ValueError, match="plane must be"):
            self._model(robot64, [0.0, 0.0, 1.0])
        assert CollisionModel(robot64, self.EMPTY).plane_xy is None

    def test_rectangle(self, robot64):
        """The base stands below the table's plane but beside the table: free only with the rectangle."""
        q = torch.tensor([Q_SCAN_END], dtype=torch.float64)
        assert bool(self._model(robot64, [0.0, 0.0, 1.0, 0.0], xy=None).in_collision(q)[0])
        assert not bool(self._model(robot64, [0.0, 0.0, 1.0, 0.0]).in_collision(q)[0])

    def test_swept_check_is_conservative(self, robot64):
        """A segment accepted by the swept check has every finely interpolated configuration free, also when
        the cells turn (the rotation term of the travel bound)."""
        q0, q1 = self._down(robot64, 0.12), self._down(robot64, 0.03)
        q1 = q1.clone()
        q1[5] += 0.6                                              # descend while turning the wrist
        path = densify(torch.stack([q0, q1]), math.radians(1.0))
        tool = [p.link in ("finger_left", "finger_right", "gripper_base", "camera_optical")
                for p in collision_primitives(robot64.urdf_text)]
        lows = [min(v for v, t in zip(primitive_lowest_naive(robot64, qi, [0, 0, 1.0, 0], 0.08, rim=90), tool,
                                      strict=True) if t) for qi in path.tolist()]
        model = self._model(robot64, [0.0, 0.0, 1.0, -0.01 - min(lows)])  # the last cm of the descent collides
        bad = model.segment_in_collision(path)
        assert bool(bad.any()) and not bool(bad.all())
        t = torch.linspace(0, 1, 11, dtype=torch.float64)[:, None]
        for k in torch.nonzero(~bad).flatten().tolist():
            fine = path[k] + t * (path[k + 1] - path[k])
            assert not bool(model.in_collision(fine).any())

    def test_cost(self, robot64):
        model = self._model(robot64, [0.0, 0.0, 1.0, 0.0])
        q = torch.stack([self._down(robot64, z) for z in (0.05, 0.035)])[None].requires_grad_(True)
        cost = model.collision_cost(q)
        T = model._poses(q.detach()[0])
        plane = model.plane_clearance(T, model._centers(T))
        world, selfc = model.clearance(q.detach()[0])
        m = model.cfg.margin
        ref = torch.relu(m - plane).pow(2).sum(-1) + torch.relu(m - selfc).pow(2).sum(-1)  # field: far away
        torch.testing.assert_close(cost[0], ref, atol=1e-12, rtol=0)
        assert float(cost[0, 1].detach()) > float(cost[0, 0].detach()) > 0
        (g,) = torch.autograd.grad(cost.sum(), q)
        assert bool(torch.isfinite(g).all()) and float(g.abs().sum()) > 0
