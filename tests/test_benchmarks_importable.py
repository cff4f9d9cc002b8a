"""``bishtorch bench`` works from an installed package: the benchmarks import without the repository's ``tests``."""

import subprocess
import sys

from bishtorch.benchmarks import available

# still take their inputs from tests/ops/test_slabs.py and tests/pipeline/test_render.py (owned by the kernel work)
NEEDS_TESTS = {"bish", "render"}

BLOCK_TESTS = """
import importlib.abc, sys
class _NoTests(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "tests" or name.startswith("tests."):
            raise ImportError("no tests package in an installed bishtorch")
sys.meta_path.insert(0, _NoTests())
for name in sys.argv[1:]:
    importlib.import_module(f"bishtorch.benchmarks.bm_{name}")
"""


def test_benchmarks_are_listed():
    assert {"scene", "segmenter", "task", "grasp", "plan"} <= set(available())


def test_benchmarks_import_without_tests():
    names = sorted(set(available()) - NEEDS_TESTS)
    out = subprocess.run([sys.executable, "-c", BLOCK_TESTS, *names], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
