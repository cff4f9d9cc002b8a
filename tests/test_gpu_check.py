"""The GPU check's dry run (``scripts/gpu_check.sh --device cpu --dry-run``): the same steps, tiny, on the CPU,
with the packages that the GPU image lacks made unimportable."""

import json
import os
import subprocess
import sys

from bishtorch.paths import REPO_ROOT


def test_gpu_check_dry_run(tmp_path):
    env = dict(os.environ, PYTHON=sys.executable)
    env.pop("BISHTORCH_BENCH_DIR", None)
    p = subprocess.run(["bash", str(REPO_ROOT / "scripts" / "gpu_check.sh"), "--device", "cpu", "--dry-run", "--out",
                        str(tmp_path)], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, (p.stdout + p.stderr)[-4000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ok"] and summary["dry_run"]
    assert summary["steps"]["pytest"]["collected"] > 0 and summary["steps"]["pytest"]["failures"] == 0
    for name in ("render", "bish_matching", "segmenter"):
        payload = json.loads((tmp_path / "bench" / f"{name}.json").read_text())
        assert payload["meta"] and payload["results"]
    assert json.loads((tmp_path / "env.json").read_text())["device"] == "cpu"


def test_gpu_pointnet_dry_run(tmp_path):
    """``scripts/gpu_pointnet.sh --dry-run``: PointNet and PointNet-TL with the paper's GPU recipe, tiny, from
    packed clouds and the copied pure-Python packages, with what the GPU image lacks made unimportable."""
    env = dict(os.environ, PYTHON=sys.executable)
    prep = subprocess.run([sys.executable, str(REPO_ROOT / "scripts" / "gpu_check.py"), "prepare", "--tiny",
                           "--pointnet"], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert prep.returncode == 0, (prep.stdout + prep.stderr)[-4000:]
    p = subprocess.run(["bash", str(REPO_ROOT / "scripts" / "gpu_pointnet.sh"), "--device", "cpu", "--dry-run",
                        "--out", str(tmp_path)], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, (p.stdout + p.stderr)[-4000:]
    assert json.loads((tmp_path / "pointnet_summary.json").read_text())["ok"]
    for run, method in (("psb15-pointnet-gpu", "PointNet"), ("psb15-pointnet-tl-gpu", "PointNet-TL")):
        res = json.loads((tmp_path / run / "results.json").read_text())
        assert res["method"] == method and res["config"]["trainer"]["amp"] and res["config"]["data"]["packed"]
        assert len(list((tmp_path / run / "folds").glob("r00_f*.json"))) == 2
