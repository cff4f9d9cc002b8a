"""``bishtorch trials [overrides]``: the paper's part-based grasping trials (Hydra at the edge).

Composes ``configs/trials.yaml`` (groups ``camera`` and ``scan``) with the overrides into
:class:`~bishtorch.eval.trials.TrialsCfg` (plus ``camera_scale`` and ``image_size``, applied here) and runs
:func:`~bishtorch.eval.trials.run_trials`: one JSON per trial under ``<out>/trials`` (finished trials are
skipped on a rerun) and ``<out>/summary.json``; prints the successes per level (Fig. 11), the failures by cause
(Fig. 12) and the phase times (Table IV).
"""

from dataclasses import replace

from bishtorch.cli.common import run_command
from bishtorch.config.convert import ConfigError, build

USAGE = """usage: bishtorch trials [key=value ...]
  bishtorch trials                                   24 trials -> outputs/trials (resumable)
  bishtorch trials max_trials=2 camera_scale=0.25 scan.poses_per_arc=3 image_size=64 out=/tmp/tr   a tiny run
Keys: out, categories, trials_per_category, parts, fractions, seed, max_trials, camera_scale, camera.*, scan.*,
      rd_root, rd_fraction, image_size, occupancy.*, task.*, variants, paper_sampler, plan_budget_s,
      plan_budget_clock, plan_group, look_again.*, refine.*, physics.*, physics_decompose, threads, progress"""


def make_cfg(d: dict):
    """Composed mapping -> :class:`~bishtorch.eval.trials.TrialsCfg` (``camera_scale`` and ``image_size`` applied)."""
    from bishtorch.eval.trials import TrialsCfg
    from bishtorch.pipeline.segmenter import SegmenterCfg

    d = dict(d)
    scale = float(d.pop("camera_scale", 1.0))
    size = d.pop("image_size", None)
    try:
        cfg = build(TrialsCfg, d)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    if scale != 1.0:
        c = cfg.camera
        cam = replace(c, width=max(8, round(c.width * scale)), height=max(6, round(c.height * scale)),
                      fx=c.fx * scale, fy=c.fy * scale, cx=c.cx * scale, cy=c.cy * scale)
        cfg = replace(cfg, camera=cam)
    if size is not None:
        seg = cfg.segmenter if isinstance(cfg.segmenter, SegmenterCfg) else SegmenterCfg()
        cfg = replace(cfg, segmenter=replace(seg, render=replace(seg.render, image_size=int(size))))
    return cfg


def format_summary(s: dict) -> str:
    """The summary's tables as text."""
    variants = s.get("variants", ["filter", "no_filter"])
    lines = [f"{s['trials']} trials; bank: {'; '.join(s['bank_source'])}", "successes (Fig. 11; physics in brackets):"]
    for k in variants:
        phys = s.get("physics_successes", {}).get(k, {})
        lines.append(f"  {k:<11} " + "  ".join(f"{lv}%: {n}" + (f" [{phys[lv]}]" if lv in phys else "")
                                                 for lv, n in s["successes"][k].items()))
    lines.append("failures by cause (Fig. 12):")
    for k in variants:
        for lv, by in s["failures"][k].items():
            lines.append(f"  {k:<11} {lv:>3}%: " + (", ".join(f"{c} {n}" for c, n in by.items() if n) or "none"))
    lines.append("time per phase, filter on (Table IV):")
    for p, t in s["times"].items():
        if t["n"]:
            lines.append(f"  {p:<28} {t['mean_s']:.3f} +- {t['std_s']:.3f} s (n={t['n']})")
    return "\n".join(lines)


def run(cfg):
    from bishtorch.eval.trials import run_trials

    return cfg, run_trials(cfg)


def show(out) -> int:
    cfg, summary = out
    print(format_summary(summary))
    print(f"-> {cfg.out}/summary.json")
    return 0


def main(argv: list[str]) -> int:
    return run_command("bishtorch trials", argv, USAGE, "trials", make_cfg, run, show,
                       help_flags=("-h", "--help", "--usage"))
