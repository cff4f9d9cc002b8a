"""``bishtorch rd-build [out=DIR] [overrides]``: build the simulated RD-like dataset (Hydra at the edge).

Composes ``configs/rd_build.yaml`` (groups ``camera`` and ``scan``) with the overrides, converts it into
:class:`RDBuildCfg` and runs :func:`bishtorch.task.rd_build.build_rd_dataset` into ``out`` (default
``outputs/rd_sim``): per object and completeness level a labelled PLY, per scene and level the fused map, and
``manifest.json``. This is a *simulated RD-like* stand-in for the paper's real-scan dataset RD, not its scans.
"""

import time
from dataclasses import dataclass, field, replace

from bishtorch.cli.common import run_command
from bishtorch.config.convert import ConfigError, build
from bishtorch.scene.scan_path import ScanPathCfg
from bishtorch.sensor.camera import CameraCfg

USAGE = """usage: bishtorch rd-build [key=value ...]
  bishtorch rd-build                               the 34 objects of the paper's RD composition -> outputs/rd_sim
  bishtorch rd-build out=/tmp/rd counts="{cup: 2, hammer: 2}" scan.poses_per_arc=3    a small one
Keys: out, counts, seed, objects_per_scene, fractions, scale, keep, threads, progress, camera.*, scan.*"""


@dataclass(frozen=True)
class RDBuildCfg:
    """``bishtorch rd-build`` settings (:class:`bishtorch.task.rd_build.RDSimCfg` plus the output folder).

    Attributes:
        out: output folder.
        counts: objects per category (``None`` = the paper's RD: 10 jug, 7 hammer, 8 fourleg, 9 cup).
        seed, objects_per_scene, fractions, scale, keep: as :class:`~bishtorch.task.rd_build.RDSimCfg`.
        camera: the depth camera (``configs/camera/astra_s.yaml``).
        scan: the scan path (``configs/scan/default.yaml``).
        threads: torch / numba CPU threads (``None`` = default).
        progress: progress bar over the scenes.
    """

    out: str = "outputs/rd_sim"
    counts: dict[str, int] | None = None
    seed: int = 0
    objects_per_scene: int = 1
    fractions: list[float] = field(default_factory=lambda: [0.25, 0.5, 0.75, 1.0])
    scale: float = 1.0
    keep: str = "labelled"
    camera: CameraCfg = field(default_factory=CameraCfg)
    scan: ScanPathCfg = field(default_factory=ScanPathCfg)
    threads: int | None = None
    progress: bool = True

    def rd_cfg(self):
        """The :class:`~bishtorch.task.rd_build.RDSimCfg` of these settings."""
        from bishtorch.data.procedural import RD_PROPORTIONS
        from bishtorch.task.flow import ScenePipelineCfg
        from bishtorch.task.rd_build import RDSimCfg

        counts = RD_PROPORTIONS if self.counts is None else self.counts
        bad = {k: v for k, v in counts.items() if not isinstance(v, int) or isinstance(v, bool) or v < 1}
        if bad:
            raise ConfigError(f"counts: expected positive integers, got {bad}")
        try:
            return RDSimCfg(counts=tuple(counts.items()), seed=self.seed, objects_per_scene=self.objects_per_scene,
                            fractions=tuple(self.fractions), scale=self.scale, keep=self.keep,
                            pipeline=replace(ScenePipelineCfg(), camera=self.camera), scan=self.scan)
        except ValueError as e:
            raise ConfigError(str(e)) from None


def run(cfg: RDBuildCfg) -> dict:
    """Build the dataset with typed settings; returns the manifest."""
    from bishtorch.task.rd_build import build_rd_dataset

    rd = cfg.rd_cfg()
    if cfg.threads:
        from bishtorch.device import set_cpu_threads

        set_cpu_threads(cfg.threads)
    return build_rd_dataset(cfg.out, rd, progress=cfg.progress)


def show(out) -> int:
    from bishtorch.data.rd_sim import RD_SIM_NAME, summary

    cfg, man, seconds = out
    print(f"{RD_SIM_NAME} dataset: {len(man['objects'])} objects, {man['scan']['poses']} scan poses, "
          f"{seconds:.0f} s -> {cfg.out}")
    print(summary(cfg.out))
    return 0


def _timed_run(cfg: RDBuildCfg):
    t0 = time.perf_counter()
    man = run(cfg)
    return cfg, man, time.perf_counter() - t0


def main(argv: list[str]) -> int:
    return run_command("bishtorch rd-build", argv, USAGE, "rd_build", lambda d: build(RDBuildCfg, d), _timed_run, show,
                       help_flags=("-h", "--help", "--usage"))
