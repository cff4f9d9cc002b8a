"""GPU check: device tests and benchmarks in one call, on a bare machine (no network, nothing installed).

    python scripts/gpu_check.py prepare                 # on a machine with trimesh: the procedural clouds
    python scripts/gpu_check.py run --device cuda --out $OUT
    python scripts/gpu_check.py run --device cpu --dry-run --out /tmp/x   # the same steps, tiny, on the CPU

``scripts/gpu_check.sh`` wraps ``run`` (``--out`` defaults to ``$OUT``). Steps, each in its own process with a
time limit, results under ``OUT``:

1. ``env.json``: versions, device, ``nvidia-smi``;
2. the device-parametrised tests, ``pytest --device=<device> -k <device>`` (the ``[cuda]`` cases) over the test
   folders that hold them, ``--continue-on-collection-errors`` (files that need a package the image lacks are
   listed as collection errors, not run) -> ``pytest.xml``, ``pytest.txt``; the dry run only collects;
3. benchmarks, JSON in ``OUT/bench`` (``$BISHTORCH_BENCH_DIR``): ``render`` (the CUDA rasterizer),
   ``bish`` (row distance, slab cutting, 40 x 600 matching), ``segmenter`` (procedural clouds: the PSB does not
   travel), ``pointnet`` (as it is);
4. ``summary.json``: every step's return code and wall time.

Every step runs with ``open3d``, ``trimesh``, ``hydra``, ``omegaconf``, ``mcap`` and ``pytorch_kinematics``
made unimportable (the stock image has none of them), so a dry run here fails where the GPU machine would.
The procedural clouds are built with trimesh; ``prepare`` writes them to ``.cache/gpu_check/`` (ignored by git:
pass it in the run's ``carry``); without the file, ``run`` builds them itself if trimesh is there.

The paper's PointNet recipe (Table III: 500 epochs, 2,048 points, AMP, 1 x 4 folds; ``trainer=gpu_paper``) is a
second call, ``pointnet`` (``scripts/gpu_pointnet.sh``): PointNet, then PointNet-TL pre-trained on the PSB's four
other categories, each ``bishtorch train ... workers=8`` into ``OUT/<run>``. The labelled PSB does not travel
(66 MB of meshes), so ``prepare --pointnet`` packs the clouds' points and labels (:mod:`bishtorch.data.packed`,
16 MB for the PSB 15, 6 MB for the TL source) and copies Hydra, OmegaConf, antlr4 and PyYAML (pure Python)
into ``.cache/gpu_check/site``, which the steps put on ``PYTHONPATH``; ``pointnet --dry-run`` runs the same two
commands, tiny, on procedural clouds.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CACHE = REPO / ".cache" / "gpu_check"
BLOCKED = ("open3d", "trimesh", "hydra", "omegaconf", "mcap", "pytorch_kinematics")
TEST_PATHS = ("tests/ops", "tests/pipeline", "tests/baselines/test_pointnet.py", "tests/grasp/test_candidates.py",
              "tests/scene/test_camera.py", "tests/scene/test_occupancy.py", "tests/scene/test_viewpoint_filter.py",
              "tests/robot/test_kinematics.py")
SITE = "import sys\nfor _m in {blocked!r}:\n    sys.modules[_m] = None  # unimportable, as on the GPU image\n"


def clouds_file(tiny: bool) -> Path:
    return CACHE / ("procedural_clouds_tiny.pt" if tiny else "procedural_clouds.pt")


def prepare(tiny: bool) -> Path:
    """Build (with trimesh) and write the procedural clouds of the segmenter benchmark."""
    sys.path.insert(0, str(REPO))
    from bishtorch.benchmarks.bm_segmenter import procedural_clouds

    path = clouds_file(tiny)
    path.unlink(missing_ok=True)
    procedural_clouds(path, tiny)
    return path


PURE_PYTHON = ("hydra", "omegaconf", "antlr4", "yaml")    # what ``bishtorch train`` needs beyond the stock image
PACKED = {"psb15": CACHE / "psb15_clouds.npz", "psb4": CACHE / "psb4_clouds.npz",
          "tiny": CACHE / "tiny_clouds.npz", "tiny_tl": CACHE / "tiny_tl_clouds.npz"}
RUNS = ("psb15-pointnet-gpu", "psb15-pointnet-tl-gpu")


def _pointnet_args(device: str, dry_run: bool) -> tuple[list[str], list[str]]:
    """``bishtorch train`` overrides of PointNet and the extra ones of PointNet-TL (dry run: tiny, procedural)."""
    if dry_run:
        base = ["data=procedural", "data.categories=[cup,hammer]", "data.per_category=3",
                f"data.packed={PACKED['tiny']}", "trainer=gpu_paper", "model=tiny", "folds=2", "workers=2",
                "trainer.epochs=2", "trainer.num_points=64", "trainer.eval_points=64", "trainer.batch_size=4"]
        tl = ["transfer.source=procedural", "transfer.categories=[jug]", "transfer.per_category=4",
              "transfer.epochs=1", f"transfer.packed={PACKED['tiny_tl']}"]
    else:
        base = ["data=psb15", f"data.packed={PACKED['psb15']}", "trainer=gpu_paper", "workers=8"]
        tl = ["transfer.source=psb", "transfer.categories=[Bearing,Bust,Mech,Vase]", "transfer.val_fraction=0.2",
              f"transfer.packed={PACKED['psb4']}"]
    return [*base, "repetitions=1", f"trainer.device={device}"], tl


def prepare_pointnet(tiny: bool) -> list[Path]:
    """Pack the clouds of the PointNet runs (the evaluated objects and the TL source; tiny: procedural) and copy
    the pure-Python packages that ``bishtorch train`` needs into ``CACHE / "site"``."""
    import dataclasses
    import shutil

    sys.path.insert(0, str(REPO))
    from baselines.pointnet.config import TrainRunCfg
    from baselines.pointnet.transfer import source_data
    from bishtorch.cli.hydra_compose import compose
    from bishtorch.config.convert import build
    from bishtorch.data.dataset import ObjectDataset
    from bishtorch.data.packed import pack_dataset

    base, tl = _pointnet_args("cpu", tiny)
    cfg = build(TrainRunCfg, compose("train", base + tl))
    out = []
    for data in (cfg.data, source_data(cfg.transfer, cfg.data, cfg.data.categories)):
        ds = ObjectDataset.from_cfg(dataclasses.replace(data, packed=None), progress=True)
        out.append(pack_dataset(ds, data.packed, data.identity()))
    site = CACHE / "site"
    shutil.rmtree(site, ignore_errors=True)
    for name in PURE_PYTHON:
        src = Path(__import__(name).__file__).parent
        shutil.copytree(src, site / name, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
        out.append(site / name)
    return out


def pointnet(device: str, out: Path, dry_run: bool) -> int:
    """PointNet and PointNet-TL, the paper's recipe (``trainer=gpu_paper``, 8 trainings at once), from the packed
    clouds; each run's folder under ``out``, the step logs and ``pointnet_summary.json`` beside them."""
    out.mkdir(parents=True, exist_ok=True)
    steps: dict = {}
    base, tl = _pointnet_args(device, dry_run)
    with tempfile.TemporaryDirectory() as site:
        blocked = tuple(m for m in BLOCKED if m not in ("hydra", "omegaconf"))   # served from CACHE / "site"
        Path(site, "sitecustomize.py").write_text(SITE.format(blocked=blocked))
        env = _env(out, Path(site))
        env["PYTHONPATH"] = os.pathsep.join([str(CACHE / "site"), env["PYTHONPATH"]])
        for name, extra in zip(RUNS, ([], tl), strict=True):
            _step(name, [sys.executable, "-m", "bishtorch", "train", *base, *extra, f"out_dir={out / name}"], env,
                  out, 600, steps)
    log = {"device": device, "dry_run": dry_run, "steps": steps, "ok": all(s["rc"] == 0 for s in steps.values())}
    (out / "pointnet_summary.json").write_text(json.dumps(log, indent=1))
    print(json.dumps(log, indent=1))
    return 0 if log["ok"] else 1


def _env(out: Path, site: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), str(REPO)])
    env["BISHTORCH_BENCH_DIR"] = str(out / "bench")
    env.setdefault("PYTHONDONTWRITEBYTECODE", "1")
    return env


DEADLINE = [float("inf")]
"""``perf_counter`` time by which every step must be done (``--budget-s``)."""


def _step(name: str, cmd: list[str], env: dict, out: Path, timeout: float, log: dict) -> int:
    t = time.perf_counter()
    timeout = max(5.0, min(timeout, DEADLINE[0] - t))
    try:
        p = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)
        rc, text = p.returncode, p.stdout + p.stderr
    except subprocess.TimeoutExpired as e:
        rc, text = 124, f"{e.stdout or ''}{e.stderr or ''}\n(timed out after {timeout} s)"
        text = text if isinstance(text, str) else text.decode(errors="replace")
    (out / f"{name}.txt").write_text(text)
    log[name] = {"rc": rc, "wall_s": round(time.perf_counter() - t, 2), "cmd": " ".join(cmd)}
    print(f"[gpu_check] {name}: rc={rc} in {log[name]['wall_s']} s", flush=True)
    return rc


def _junit(path: Path, text: str) -> dict:
    """Counts of the pytest run: tests, failures (test failures), errors (collection errors: files that need a
    package the image lacks, and setup errors), skipped, the files that did not collect, and how many tests were
    collected (from the summary line)."""
    import re
    import xml.etree.ElementTree as ET

    m = re.search(r"(\d+)(?:/\d+)? tests? collected", text)
    n: dict = {"collected": int(m.group(1)) if m else 0}
    if path.is_file():
        root = ET.parse(path).getroot()
        suite = root if root.tag == "testsuite" else root.find("testsuite")
        n.update({k: int(suite.get(k, 0)) for k in ("tests", "failures", "errors", "skipped")})
        n["not_collected"] = sorted(c.get("name", "") for c in suite.iter("testcase")
                                    if (e := c.find("error")) is not None and "collection" in (e.get("message") or ""))
        n["collected"] = n["collected"] or n["tests"] - len(n["not_collected"])
    return n


def _env_report(device: str) -> dict:
    import torch

    info = {"python": platform.python_version(), "torch": torch.__version__, "cuda": torch.version.cuda,
            "cuda_available": torch.cuda.is_available(), "device": device, "cpu_count": os.cpu_count(),
            "load_average": list(os.getloadavg())}
    if torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(0)
    try:
        import numba

        info["numba"] = numba.__version__
    except ImportError:
        info["numba"] = None
    try:
        info["nvidia_smi"] = subprocess.run(["nvidia-smi"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired):
        info["nvidia_smi"] = None
    return info


def run(device: str, out: Path, dry_run: bool, budget_s: float = 470.0) -> int:
    DEADLINE[0] = time.perf_counter() + budget_s
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench").mkdir(exist_ok=True)
    log: dict = {"device": device, "dry_run": dry_run, "steps": {}}
    steps = log["steps"]
    with tempfile.TemporaryDirectory() as site:
        Path(site, "sitecustomize.py").write_text(SITE.format(blocked=BLOCKED))
        env = _env(out, Path(site))
        py = [sys.executable]
        (out / "env.json").write_text(json.dumps(_env_report(device), indent=1))
        clouds = clouds_file(dry_run)
        if not clouds.is_file():  # built here if trimesh is at hand (not blocked for this step)
            _step("prepare", py + [str(Path(__file__).resolve()), "prepare"] + (["--tiny"] if dry_run else []),
                  dict(os.environ, PYTHONPATH=str(REPO)), out, 300, steps)
        paths = [p for p in TEST_PATHS if (REPO / p).exists()]
        pytest = py + ["-m", "pytest", *paths, f"--device={device}", "-k", device, "-q", "-p", "no:cacheprovider",
                       "--continue-on-collection-errors", f"--junitxml={out / 'pytest.xml'}"]
        # no plugin autoload: the stock image has bare pytest, and a blocked package's plugin would break it
        _step("pytest", pytest + (["--collect-only"] if dry_run else []), dict(env, PYTEST_DISABLE_PLUGIN_AUTOLOAD="1"),
              out, 150 if not dry_run else 120, steps)
        steps["pytest"].update(_junit(out / "pytest.xml", (out / "pytest.txt").read_text()))
        tiny = ["--tiny"] if dry_run else []
        configs = ", configs=((1, 'numba'),)" if device == "cpu" else ""  # one CPU config in the dry run
        render = ("from bishtorch.benchmarks import bm_render as b; "
                  "from bishtorch.benchmarks.common import write_result; "
                  f"r = b.run({device!r}, repeats={1 if dry_run else 5}, naive_views=(){configs}); "
                  f"print(write_result('render', {{{device!r}: r}}, device={device!r}))")
        _step("bench_render", py + ["-c", render], env, out, 90, steps)
        _step("bench_bish", py + ["-m", "bishtorch.benchmarks.bm_bish", "--device", device] + tiny, env, out, 150,
              steps)
        _step("bench_segmenter", py + ["-m", "bishtorch.benchmarks.bm_segmenter", "--device", device, "--source",
                                       "procedural", "--clouds", str(clouds), "--repeats", "1" if dry_run else "3"]
              + tiny, env, out, 150, steps)
        if not dry_run:
            _step("bench_pointnet", py + ["-m", "bishtorch.benchmarks.bm_pointnet", "--device", device], env, out, 120,
                  steps)
    t = steps["pytest"]
    log["ok"] = (all(s["rc"] == 0 for k, s in steps.items() if k != "pytest")
                 and t["rc"] in (0, 1) and t.get("failures", 1) == 0 and t.get("collected", 0) > 0)
    (out / "summary.json").write_text(json.dumps(log, indent=1))
    print(json.dumps(log, indent=1))
    return 0 if log["ok"] else 1


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    pp = sub.add_parser("prepare", help="build the procedural clouds (needs trimesh)")
    pp.add_argument("--tiny", action="store_true")
    pp.add_argument("--pointnet", action="store_true",
                    help="also pack the PointNet runs' clouds (needs the PSB unless --tiny) and copy Hydra")
    pn = sub.add_parser("pointnet", help="the paper's PointNet recipe (PointNet, PointNet-TL) from the packed clouds")
    pn.add_argument("--device", default="cuda")
    pn.add_argument("--out", type=Path, default=Path(os.environ.get("OUT", "gpu_check_out")))
    pn.add_argument("--dry-run", action="store_true", help="tiny procedural runs (CPU smoke run)")
    pr = sub.add_parser("run", help="tests and benchmarks")
    pr.add_argument("--device", default="cuda")
    pr.add_argument("--out", type=Path, default=Path(os.environ.get("OUT", "gpu_check_out")))
    pr.add_argument("--dry-run", action="store_true", help="tiny sizes, tests collected only (CPU smoke run)")
    pr.add_argument("--budget-s", type=float, default=470.0, help="all steps end by then (default: under 8 min)")
    a = p.parse_args(argv)
    if a.cmd == "prepare":
        print(prepare(a.tiny))
        if a.pointnet:
            print(*prepare_pointnet(a.tiny), sep="\n")
        return 0
    if a.cmd == "pointnet":
        return pointnet(a.device, a.out, a.dry_run)
    return run(a.device, a.out, a.dry_run, a.budget_s)


if __name__ == "__main__":
    raise SystemExit(main())
