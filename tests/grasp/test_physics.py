"""MuJoCo physics check of a grasp: a grasp across a cylinder lifts it, fingers closing on air fail, a grasp on
the wrong part is reported as such, a broken model is a named failure, friction matters, a procedural mesh works,
and the core package works without mujoco."""

import os
import subprocess
import sys

import numpy as np
import pytest

from bishtorch.grasp.physics import (
    COMPILE_FAILED,
    HAND_COLLISION,
    NO_CONTACT,
    NOT_LIFTED,
    PART_NOT_TOUCHED,
    SUCCESS,
    PhysicsCfg,
    Piece,
    pieces_from_mesh,
    side_grasp,
    simulate_grasp,
)
from bishtorch.paths import REPO_ROOT
from bishtorch.testing.scenes.physics import CAP, CENTER, CYLINDER

pytest.importorskip("mujoco")

def _at(xyz) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = xyz
    return T




class TestSimulateGrasp:
    def test_grasp_across_cylinder_lifts_it(self):
        res = simulate_grasp([CYLINDER], side_grasp(CENTER), part=0)
        assert res.cause == SUCCESS and res.success
        assert res.rise > 0.8 * PhysicsCfg().lift and res.touched_parts == (0,) and res.contacts_after_close > 0

    def test_top_down_grasp_lifts_it(self):
        res = simulate_grasp([CYLINDER], side_grasp((0.9, 0.0, 0.10), approach=(0, 0, -1)), part=0)
        assert res.success

    def test_fingers_closing_on_air_fail(self):
        res = simulate_grasp([CYLINDER], side_grasp((0.9, 0.15, 0.06)), part=0)
        assert res.cause == NO_CONTACT and not res.success and res.touched_parts == ()
        assert abs(res.rise) < 0.005  # the object stayed on the table

    def test_wrong_part_is_reported(self):
        res = simulate_grasp([CYLINDER, CAP], side_grasp(CENTER), part=1)
        assert res.cause == PART_NOT_TOUCHED and not res.success
        assert res.rise > 0.08 and 1 not in res.touched_parts and 0 in res.touched_parts
        assert simulate_grasp([CYLINDER, CAP], side_grasp(CENTER), part=0).success

    def test_low_friction_slips(self):
        res = simulate_grasp([CYLINDER], side_grasp(CENTER), part=0, cfg=PhysicsCfg(friction=0.05))
        assert res.cause == NOT_LIFTED and res.rise < 0.08

    def test_hand_inside_the_object(self):
        res = simulate_grasp([CYLINDER], side_grasp(CENTER, depth=0.0), part=0)  # palm 3 cm deep in the cylinder
        assert res.cause == HAND_COLLISION and res.steps == 0

    @pytest.mark.parametrize("piece", [Piece(0, "sphere", (0.0,), _at(CENTER)), Piece(0, "box", (0.01,), _at(CENTER)),
                                       Piece(0, "torus", (0.01,), _at(CENTER))])
    def test_broken_model_is_a_named_failure(self, piece):
        res = simulate_grasp([piece], side_grasp(CENTER), part=0)
        assert res.cause == COMPILE_FAILED and res.message and not res.success

    def test_torch_pose(self):
        torch = pytest.importorskip("torch")
        assert simulate_grasp([CYLINDER], torch.from_numpy(side_grasp(CENTER)), part=0).success


class TestMeshObject:
    def test_cup_body_and_handle(self):
        from bishtorch.data.procedural import make_object

        mesh = make_object("cup", 0)
        V = mesh.vertices + np.array([0.9, 0.0, 0.0])
        pieces = pieces_from_mesh(V, mesh.faces, mesh.face_labels)
        assert sorted({p.label for p in pieces}) == [0, 1] and all(p.kind == "mesh" for p in pieces)
        body = V[np.unique(mesh.faces[mesh.face_labels == 0])]
        cx, zc = 0.5 * (body[:, 0].min() + body[:, 0].max()), 0.5 * body[:, 2].max()
        res = simulate_grasp(pieces, side_grasp((cx, 0.0, zc)), part=0)  # from -x, away from the handle
        assert res.success and res.touched_parts == (0,)
        res = simulate_grasp(pieces, side_grasp((cx, 0.0, zc)), part=1)
        assert res.cause == PART_NOT_TOUCHED


def test_core_works_without_mujoco():
    """Our modules never import mujoco at import time: with it blocked, the core and this module import, and a
    simulation is a named failure. (pytorch_kinematics 0.10 itself imports mujoco when it is installed.)"""
    code = ("import sys; sys.modules['mujoco'] = None; "
            "import bishtorch, bishtorch.grasp, bishtorch.plan, bishtorch.task; "
            "from bishtorch.grasp.physics import Piece, side_grasp, simulate_grasp; import numpy as np; "
            "print(simulate_grasp([Piece(0, 'sphere', (0.03,), np.eye(4))], side_grasp((0, 0, 0.03)), 0).cause)")
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO_ROOT,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == COMPILE_FAILED


class TestCoACD:
    def test_ring_wall_grasp_needs_convex_pieces(self, tmp_path, monkeypatch):
        """A finger inside a ring's hole is inside the ring's hull (one mesh geom) but free of CoACD's pieces."""
        coacd = pytest.importorskip("coacd")
        trimesh = pytest.importorskip("trimesh")
        ring = trimesh.creation.annulus(r_min=0.03, r_max=0.04, height=0.03, sections=24)
        V, F = np.asarray(ring.vertices), np.asarray(ring.faces)
        L = np.zeros(len(F), dtype=np.int64)
        pose = _at((0.9, 0.0, 0.015))
        grasp = side_grasp((0.9, 0.035, 0.015), depth=0.05, approach=(0, 0, -1), closing=(0, 1, 0))  # pinch the wall
        hull = pieces_from_mesh(V, F, L, pose=pose)
        assert len(hull) == 1 and simulate_grasp(hull, grasp, part=0).cause == HAND_COLLISION
        pieces = pieces_from_mesh(V, F, L, pose=pose, decompose="coacd", cache=tmp_path)
        assert len(pieces) > 2 and len(list(tmp_path.glob("*.npz"))) == 1
        assert simulate_grasp(pieces, grasp, part=0).success

        def no_coacd(*a, **k):
            raise AssertionError("CoACD ran again: the cache was not used")

        monkeypatch.setattr(coacd, "run_coacd", no_coacd)
        again = pieces_from_mesh(V, F, L, pose=pose, decompose="coacd", cache=tmp_path)
        assert all(np.array_equal(a.vertices, b.vertices) for a, b in zip(pieces, again, strict=True))
