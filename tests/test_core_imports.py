"""The core imports without the heavy optional packages (the GPU machine's stock image has none of them)."""

import subprocess
import sys

from bishtorch.paths import REPO_ROOT

BLOCKED = ("open3d", "trimesh", "hydra", "omegaconf", "mcap")
CODE = f"""
import importlib, pkgutil, sys
for m in {BLOCKED!r}:
    sys.modules[m] = None  # "import m" now raises ImportError
import baselines, bishtorch.ops, bishtorch.pipeline
mods = ["bishtorch.structures", "bishtorch.data.procedural", "bishtorch.data.surfels", "bishtorch.threads",
        "bishtorch.device"]
for pkg in (bishtorch.ops, bishtorch.pipeline, baselines):
    mods += [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".")]
bad = []
for m in mods:
    try:
        importlib.import_module(m)
    except Exception as e:
        bad.append(f"{{m}}: {{e!r}}")
print(len(mods))
assert not bad, bad
"""


def test_core_imports_without_heavy_packages():
    out = subprocess.run([sys.executable, "-c", CODE], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300,
                         env={"PYTHONPATH": str(REPO_ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr[-3000:]
    assert int(out.stdout.split()[-1]) > 30  # the module walk found the packages
