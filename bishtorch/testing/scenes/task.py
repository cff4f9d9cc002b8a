"""A small simulated task scene shared by the task tests: a mug and a hammer on the table, scanned along a short
path by a small camera, fused, clustered and segmented against a tiny bank of other procedural objects."""

import torch

from bishtorch.data.procedural import make_object
from bishtorch.data.surfels import SurfelCfg, mesh_to_surfels
from bishtorch.grasp import CandidateCfg
from bishtorch.perception.fusion import FusionCfg
from bishtorch.perception.occupancy import OccupancyCfg, build_occupancy
from bishtorch.perception.stages import fuse_scan
from bishtorch.pipeline.bank import BankCfg
from bishtorch.pipeline.render import RenderCfg
from bishtorch.pipeline.segmenter import BishSegmenter, SegmenterCfg
from bishtorch.pipeline.views import ViewsCfg
from bishtorch.scene.noise import NoiseCfg
from bishtorch.scene.scan import simulate_scan
from bishtorch.scene.scan_path import ScanPathCfg, make_scan_path
from bishtorch.scene.tabletop import make_scene
from bishtorch.sensor.camera import CameraCfg
from bishtorch.task import TaskCfg, segment_map

CAM = CameraCfg.from_fov(160, 120, CameraCfg().fov_x_deg, min_range=0.4, max_range=2.0)
PATH_CFG = ScanPathCfg(poses_per_arc=6, ik_starts=2, ik_iters=60)
SEG_CFG = SegmenterCfg(ViewsCfg(), RenderCfg(image_size=64), BankCfg(k_proto=1))
OCC_CFG = OccupancyCfg(hi=(1.35, 0.5, 0.4), ray_stride=2)
TASK_CFG = TaskCfg(max_grasps=10, candidates=CandidateCfg(num_samples=60))  # plan.max_goals 16 (default)
MUG_SCALE = 1.6          # the procedural cup is 8.7 cm tall; scaled to a 14 cm mug


def _scaled(mesh, s):
    mesh.vertices = mesh.vertices * s
    return mesh


def build(cup_seed=0, placement_seed=0, scale=MUG_SCALE):
    """``dict(scene, scan, fused, stages, occ, objects)`` of the test scene."""
    path = make_scan_path(PATH_CFG)
    scene = make_scene([_scaled(make_object("cup", cup_seed), scale), make_object("hammer", 1)], seed=placement_seed)
    scan = simulate_scan(scene, path, CAM, NoiseCfg(), seed=3)
    fused = fuse_scan(scan, CAM, FusionCfg(voxel_size=0.005, pixel_stride=2))
    cfg = SurfelCfg(method="sample", num_points=600, half_diagonal_m=None, radius_rule="knn")
    clouds = [mesh_to_surfels(_scaled(make_object(c, s, f"{c}_{s}"), scale if c == "cup" else 1.0), cfg)
              for c in ("cup", "hammer") for s in range(5, 8)]
    segmenter = BishSegmenter.build(clouds, SEG_CFG)
    stages = segment_map(fused, scan.poses, segmenter, scene=scene)
    occ = build_occupancy(scan.frames.depth, scan.poses, CAM, OCC_CFG)
    objects = {o.object_id: o.category for o in scene.objects}
    return {"scene": scene, "scan": scan, "fused": fused, "stages": stages, "occ": occ, "objects": objects,
            "segmenter": segmenter}


def mug_handle(w: dict) -> dict:
    """The mug's cluster in ``w`` (:func:`build`), its handle's map rows and the grasp plan on the handle
    (``{"cluster", "rows", "plan"}``)."""
    from bishtorch.grasp import plan_grasps
    from bishtorch.grasp.quality import AnalyticScorer

    st, f = w["stages"], w["fused"]
    cup = next(c for c in st.clusters if c.category == "cup")
    cl = st.segmentation.clusters[cup.index]
    rows = cl.index[cup.labels == 1]
    mask = torch.zeros(len(f), dtype=torch.bool)
    mask[rows] = True
    plan = plan_grasps(f.points, f.normals, mask, TASK_CFG.hand, TASK_CFG.candidates,
                       AnalyticScorer(TASK_CFG.hand, TASK_CFG.quality))
    return {"cluster": cl, "rows": rows, "plan": plan}


if __name__ == "__main__":   # search helper: which seeds give a successful mug-handle task
    import sys

    from bishtorch.robot import Robot
    from bishtorch.task import grasp_task

    torch.set_num_threads(1)
    robot = Robot.load(dtype=torch.float32)
    for cs in range(int(sys.argv[1]) if len(sys.argv) > 1 else 3):
        for ps in range(3):
            w = build(cs, ps)
            st = w["stages"]
            r = grasp_task((w["fused"], st.segmentation, st.clusters), w["occ"], robot, "cup", "handle", TASK_CFG,
                           q_scan=w["scan"].q, object_categories=w["objects"], seconds=st.phase_seconds())
            print(cs, ps, r.success, r.cause, r.message[:100], flush=True)
