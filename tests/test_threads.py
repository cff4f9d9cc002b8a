"""The CPU thread policy (bishtorch.threads)."""

import subprocess
import sys

import pytest
import torch

from bishtorch import threads
from bishtorch.paths import REPO_ROOT


@pytest.fixture
def restore_threads():
    n = torch.get_num_threads()
    yield
    threads.set_cpu_threads(n)


def test_set_cpu_threads_torch_and_numba(restore_threads):
    threads.set_cpu_threads(1)
    assert torch.get_num_threads() == 1
    numba = pytest.importorskip("numba")
    assert numba.get_num_threads() == 1
    threads.set_cpu_threads(0)  # at least one
    assert torch.get_num_threads() == 1


def test_device_reexport():
    from bishtorch.device import set_cpu_threads

    assert set_cpu_threads is threads.set_cpu_threads


def test_default_and_env(monkeypatch, restore_threads):
    monkeypatch.delenv(threads.ENV_VAR, raising=False)
    assert threads.default_cpu_threads() == threads.DEFAULT_THREADS == 1
    assert threads.apply_thread_policy() == 1 and torch.get_num_threads() == 1
    monkeypatch.setenv(threads.ENV_VAR, "2")
    assert threads.default_cpu_threads() == 2
    assert threads.apply_thread_policy(1) == 1
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv(threads.ENV_VAR, bad)
        with pytest.raises(ValueError, match=threads.ENV_VAR):
            threads.default_cpu_threads()


def test_passive_wait_env():
    env = threads.passive_wait_env({"A": "1"})
    assert env == {"A": "1", "OMP_WAIT_POLICY": "PASSIVE", "KMP_BLOCKTIME": "0"}


def test_prefer_passive_wait_only_before_torch():
    code = ("import os, sys\nfrom bishtorch import threads\nassert 'torch' not in sys.modules\n"
            "assert threads.prefer_passive_wait()\nassert os.environ['OMP_WAIT_POLICY'] == 'PASSIVE'\n"
            "import torch\nassert not threads.prefer_passive_wait()\nprint(threads.thread_state()['torch_threads'])")
    env = {"PYTHONPATH": str(REPO_ROOT), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr

