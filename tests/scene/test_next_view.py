"""Next-best-view score: the batched kernel against its loop twin, and what it prefers on a hand-made grid."""

import torch

from bishtorch._reference.scene import view_scores_naive
from bishtorch.perception.next_view import NextViewCfg, unknown_targets, view_candidates, view_scores
from bishtorch.perception.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyCfg, OccupancyGrid
from bishtorch.sensor.camera import CameraCfg, look_at

CAM = CameraCfg(width=32, height=24, fx=24.0, fy=24.0, cx=16.0, cy=12.0, min_range=0.3, max_range=2.0)
CFG = OccupancyCfg(lo=(0.0, -0.3, 0.0), hi=(0.6, 0.3, 0.3), resolution=0.05)


def _grid(states: torch.Tensor) -> OccupancyGrid:
    """A grid with the given ``[X, Y, Z]`` states (log-odds +-1, observed where not UNKNOWN)."""
    g = OccupancyGrid(CFG, torch.float64)
    g.logodds[:] = torch.where(states == OCCUPIED, 2.0, -2.0).double()
    g.observed[:] = states != UNKNOWN
    return g


def _scene_states() -> torch.Tensor:
    """Free space; an occupied wall at x index 6 (y >= 0 half); an unknown block behind it at x 8..9."""
    st = torch.full(CFG.shape, FREE, dtype=torch.int8)
    st[6, 6:, :4] = OCCUPIED
    st[8:10, 3:9, :3] = UNKNOWN
    return st


def test_kernel_matches_loop_twin():
    g = _grid(_scene_states())
    gen = torch.Generator().manual_seed(0)
    st = g.states()
    st.view(-1)[torch.randperm(st.numel(), generator=gen)[:60]] = UNKNOWN       # scattered unknown voxels in front
    g.observed[:] = st != UNKNOWN
    lo, hi = torch.tensor([0.3, -0.3, 0.0]), torch.tensor([0.6, 0.3, 0.2])
    targets = unknown_targets(g, lo, hi, max_targets=40)
    assert 0 < len(targets) <= 40 and (g.state(targets) == UNKNOWN).all()
    poses = view_candidates(torch.tensor([0.45, 0.0, 0.05], dtype=torch.float64),
                            NextViewCfg(radii=(0.5, 0.9), elevations_deg=(20.0, 50.0), azimuths=6))
    assert poses.shape == (24, 4, 4)
    out = {}
    for decay in (1.0, 0.6):
        cfg = NextViewCfg(decay=decay, step_fraction=0.5, chunk_elements=5000)  # several chunks
        out[decay] = view_scores(g, poses, targets, CAM, cfg)
        slow = view_scores_naive(g.states(), CFG.lo, CFG.resolution, poses, targets, CAM, decay, 0.5 * CFG.resolution)
        torch.testing.assert_close(out[decay], torch.tensor(slow, dtype=torch.float64), atol=1e-9, rtol=1e-9)
    # views differ; unknown voxels in front lower a score, never raise it
    assert out[1.0].min() < out[1.0].max() <= len(targets)
    assert (out[0.6] <= out[1.0]).all() and (out[0.6] < out[1.0]).any()


def test_prefers_the_side_that_is_not_walled_off():
    g = _grid(_scene_states())
    targets = unknown_targets(g, torch.tensor([0.35, -0.3, 0.0]), torch.tensor([0.6, 0.3, 0.3]))
    centre = torch.tensor([0.45, 0.0, 0.1], dtype=torch.float64)
    # two views from the front (-x): one looking through the wall's gap (y < 0), one through the wall (y > 0)
    eyes = torch.tensor([[-0.1, -0.2, 0.1], [-0.1, 0.2, 0.1]], dtype=torch.float64)
    poses = look_at(eyes, centre.expand(2, 3))
    s = view_scores(g, poses, targets, CAM, NextViewCfg(decay=1.0))
    assert s[0] > s[1] > 0
    # a view looking away sees nothing
    away = look_at(torch.tensor([[-0.1, 0.0, 0.1]], dtype=torch.float64), torch.tensor([[-1.0, 0.0, 0.1]],
                                                                                        dtype=torch.float64))
    assert float(view_scores(g, away, targets, CAM)[0]) == 0.0
    # nothing unknown: no target, all scores zero
    none = _grid(torch.full(CFG.shape, FREE, dtype=torch.int8))
    empty = unknown_targets(none, torch.tensor([0.0, -0.3, 0.0]), torch.tensor([0.6, 0.3, 0.3]))
    assert empty.shape == (0, 3) and (view_scores(none, poses, empty, CAM) == 0).all()
