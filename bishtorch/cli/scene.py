"""``bishtorch segment-scene REC.mcap [category=cup] [out=DIR] [overrides]``: a scan recording to segmented objects.

Parses the overrides, composes ``configs/scene.yaml`` into :class:`~bishtorch.cli.settings.SegmentSceneCfg` and runs
:func:`bishtorch.task.recorded.segment_recording`: it reads the MCAP recording, TSDF-fuses its frames, finds the
table plane and the object clusters, builds the BiSH-PA image bank of the labelled dataset (``data=``, the
procedural objects by default, as ``bishtorch demo``; cached under ``bank_cache`` or ``<cache>/banks``, keyed by
the settings) or loads it, runs the viewpoint-aware filter against the recording's camera poses, and
categorizes and segments every cluster. With ``category=NAME`` it reports the clusters predicted as ``NAME``,
the most confident first (confidence = the relative margin between the best and second-best category scores).

Writes to ``out`` (default ``outputs/segment-scene/<recording stem>``), each file complete or not at all
(staged in a temporary folder, ``result.json`` last):

- ``segmented.ply``: the fused scene, cluster points coloured by predicted part (:data:`bishtorch.viz.PALETTE`),
  the rest grey;
- ``scene.png``: the clusters coloured by predicted part with their predicted categories, seen from a scan pose
  and from above;
- ``segmented.mcap``: a copy of the recording with the derived data appended (``/map/fused``,
  ``/map/clusters``, ``/segmentation/parts``; :func:`~bishtorch.io.recording.append_derived`);
- ``result.json``: per cluster its size, predicted category, scores, confidence, views kept and per-phase
  seconds (plus the ground truth when the recording has it), and the per-phase seconds of the whole run.

A bad recording, a scan without clusters, an unknown category or none of the clusters of the requested
category: a one-line message on stderr, exit code 2, nothing written. The settings the demo's scene part shares
with this command (:class:`~bishtorch.task.flow.SceneStagesCfg`: fusion, clusters, viewpoint filter) are in
``configs/scene.yaml`` and under ``scene.pipeline`` in ``configs/demo.yaml``; ``bishtorch segment-scene
outputs/demo/scan.mcap`` reproduces the demo's scene result when both run on the same settings.
"""

import dataclasses
from pathlib import Path

from bishtorch.cli.common import run_command
from bishtorch.cli.settings import SegmentSceneCfg
from bishtorch.config.convert import ConfigError, build

__all__ = ["settings_record", "run", "main"]

USAGE = ("usage: bishtorch segment-scene REC.mcap [category=NAME] [out=DIR] [key=value ...]\n"
         "  e.g. bishtorch segment-scene outputs/demo/scan.mcap category=cup out=/tmp/seg\n"
         "  settings: configs/scene.yaml (data=, views=, render.*, bank.*, bish=, pipeline.fusion.*, ...)")


def settings_record(cfg: SegmentSceneCfg) -> dict:
    """The settings written to ``result.json``."""
    return {k: dataclasses.asdict(getattr(cfg, k)) for k in ("data", "views", "render", "bank", "bish", "pipeline")}


def bank_source(cfg: SegmentSceneCfg):
    """The :class:`~bishtorch.task.recorded.BankSource` of the settings."""
    from bishtorch.task.recorded import BankSource

    return BankSource(cfg.data, cfg.segmenter_cfg(), cfg.bank_cache, cfg.progress)


def run(cfg: SegmentSceneCfg) -> dict:
    """Run ``segment-scene`` with typed settings; returns what is written to ``result.json``.

    Raises:
        RecordingError, SceneError, ConfigError: bad recording, no cluster, unknown category / no cluster of it.
    """
    from bishtorch.device import resolve_device
    from bishtorch.task.recorded import segment_recording

    if not cfg.recording:
        raise ConfigError("no recording given: bishtorch segment-scene REC.mcap [key=value ...]")
    path = Path(cfg.recording)
    out = Path(cfg.out) if cfg.out else Path("outputs") / "segment-scene" / path.stem
    return segment_recording(path, out, bank_source(cfg), cfg.pipeline, resolve_device(cfg.device), cfg.category,
                             cfg.pose_tolerance_ns, settings_record(cfg))


def input_errors() -> tuple[type[BaseException], ...]:
    """The errors of a bad input that ``segment-scene`` and ``grasp`` report in one line (exit code 2)."""
    from bishtorch.io.recording import RecordingError
    from bishtorch.pipeline.bank import BankMismatchError
    from bishtorch.sensor.frames import SceneError
    from bishtorch.task.grasping import TaskError

    return (RecordingError, SceneError, TaskError, BankMismatchError, FileNotFoundError, RuntimeError)


def show(result: dict) -> int:
    sec = result["seconds"]
    bank = result["bank"]
    print(f"{result['recording']}: {result['frames']} frames of {result['camera']['width']}x"
          f"{result['camera']['height']}, {result['map_points']} fused points, {len(result['clusters'])} clusters; "
          f"bank of {bank['objects']} objects ({'loaded' if bank['loaded'] else 'built'}: {bank['path']})")
    clusters = result["clusters"]
    if result["selected"] is not None:
        by = {c["index"]: c for c in clusters}
        clusters = [by[i] for i in result["selected"]]
        print(f"  clusters of category {result['category']} (most confident first):")
    for c in clusters:
        print("  " + cluster_line(c))
    print("  seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in sec.items()))
    for p in result["files"]:
        print(f"  wrote {p}")
    return 0


def cluster_line(c: dict) -> str:
    """One cluster record in words."""
    line = (f"{c['name']} ({c['points']} points, {c['views_kept']} views): {c['category']}, "
            f"confidence {c['confidence']:.2f}")
    t = c.get("truth")
    if t:
        line += f" [truth: {t.get('category', '?')} {t.get('name', '')}".rstrip()
        if t.get("point_accuracy") is not None:
            line += f", {100 * t['point_accuracy']:.1f} % of points correct"
        line += "]"
    return line


def main(argv: list[str]) -> int:
    return run_command("bishtorch segment-scene", argv, USAGE, "scene", lambda d: build(SegmentSceneCfg, d), run,
                       show, errors=input_errors(), recording="REC.mcap [key=value ...]")
