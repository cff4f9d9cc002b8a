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
