"""``bishtorch demo [overrides]``: the main job on the embedded default (procedural objects, no download).

Composes ``configs/demo.yaml`` into :class:`~bishtorch.cli.settings.DemoCfg`, ``DemoSceneCfg`` and ``DemoGraspCfg``
and runs :func:`bishtorch.task.demo.run_demo` (what it does and writes: :mod:`bishtorch.task.demo`): a held-out
object segmented against the bank of the others, then the scene part (a scanned two-object table, recorded, fused,
clustered and segmented as ``bishtorch segment-scene`` does) and the grasping task on it (as ``bishtorch grasp``).
A bad setting: one line on stderr, exit code 2; a task failure is reported in the summary, never raised.
"""


from bishtorch.cli.common import run_command
from bishtorch.cli.scene import cluster_line
from bishtorch.cli.settings import DemoCfg, DemoGraspCfg, DemoSceneCfg
from bishtorch.config.convert import ConfigError, build

__all__ = ["build_settings", "run", "main"]

USAGE = "usage: bishtorch demo [key=value ...]   e.g. bishtorch demo data.per_category=2 out_dir=/tmp/demo"


def build_settings(d: dict):
    """The composed ``configs/demo.yaml`` -> ``(DemoCfg, DemoSceneCfg, DemoGraspCfg)`` (its ``scene`` and
    ``scene.grasp`` parts)."""
    d = dict(d)
    scene_d = dict(d.pop("scene", None) or {})
    grasp = build(DemoGraspCfg, scene_d.pop("grasp", None) or {}, "scene.grasp")
    return build(DemoCfg, d), build(DemoSceneCfg, scene_d, "scene"), grasp


def checked_settings(d: dict):
    """:func:`build_settings`, then the checks that fail before any work: the scaled camera, the grasp request."""
    from bishtorch.task import TaskError, part_index

    cfg, scene, grasp = build_settings(d)
    if scene.enabled:
        scene.scaled_camera()
    if scene.enabled and grasp.enabled:
        try:
            part_index(grasp.category, grasp.part)
        except TaskError as e:
            raise ConfigError(f"scene.grasp: {e}") from None
    return cfg, scene, grasp


def run(cfg: DemoCfg, scene: DemoSceneCfg | None = None, grasp: DemoGraspCfg | None = None) -> dict:
    """Run the demo with typed settings (``scene`` / ``grasp`` ``None`` or disabled: no scene part / no grasp);
    returns the summary written to ``summary.json``."""
    from bishtorch.device import resolve_device
    from bishtorch.task.demo import DemoScene, GraspRequest, run_demo

    sc = gr = None
    if scene is not None and scene.enabled:
        sc = DemoScene(tuple(scene.objects), scene.object_seed, scene.placement_seed, scene.noise_seed, scene.scan,
                       scene.pipeline_cfg())
        if grasp is not None and grasp.enabled:
            gr = GraspRequest(grasp.category, grasp.part, grasp.occupancy, grasp.task)
    return run_demo(cfg.data, cfg.segmenter_cfg(), cfg.out_dir, resolve_device(cfg.device), cfg.holdout, sc, gr)


def input_errors() -> tuple[type[BaseException], ...]:
    from bishtorch.io.recording import RecordingError
    from bishtorch.sensor.frames import SceneError

    return (FileNotFoundError, SceneError, RecordingError)


def show(summary: dict) -> int:
    acc = summary["point_accuracy"]
    print(f"held-out object {summary['holdout']} ({summary['category']}, {summary['points']} points, "
          f"{summary['views']} views of {summary['image_size'][0]}x{summary['image_size'][1]}) against a bank of "
          f"{summary['bank_objects']} objects ({summary['bank_build_seconds']:.1f} s to build)")
    print(f"  categorized as {summary['predicted_category']} "
          f"({'correct' if summary['category_correct'] else 'WRONG'}), in {summary['predict_seconds']:.2f} s "
          f"on {summary['device']}")
    print(f"  point accuracy: {100 * acc:.2f} %" if acc is not None else
          "  point accuracy: not defined (wrong category: the labels belong to another label set)")
    sc = summary.get("scene")
    if sc is not None:
        objs = ", ".join(f"{o['name']} ({o['category']})" for o in sc["objects"])
        print(f"scene: {objs} scanned from {sc['poses']} poses at {sc['camera']['width']}x{sc['camera']['height']}; "
              f"{sc['map_points']} fused points, {len(sc['clusters'])} clusters, {sc['total_seconds']:.1f} s")
        for c in sc["clusters"]:
            print("  " + cluster_line(c))
        print("  seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in sc["seconds"].items()))
        g = sc.get("grasp")
        if g is not None:
            what = (f"planned on cluster {g['target_cluster']} (score {g['grasp_score']:.3f}, "
                    f"{g['trajectory']['waypoints']} waypoints)" if g["status"] == "planned"
                    else f"{g['status']}: {g['cause'] or ''} {' '.join(g['message'].split())}".strip())
            print(f"grasp: the {g.get('category', '?')} by its {g.get('part', '?')}: {what}; "
                  f"{g['seconds']['total']:.1f} s")
    for p in summary["files"]:
        print(f"  wrote {p}")
    return 0


def main(argv: list[str]) -> int:
    return run_command("bishtorch demo", argv, USAGE, "demo", checked_settings, lambda c: run(*c), show,
                       errors=input_errors())
