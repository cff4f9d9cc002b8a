"""The process memory policy (bishtorch.memory)."""

import sys

import pytest

from bishtorch import memory


def test_opt_out(monkeypatch):
    monkeypatch.setenv(memory.ENV_VAR, "default")
    assert memory.retain_freed_memory() is False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_applies_on_glibc():
    """In a process of its own: the policy changes the allocator for the rest of the process."""
    import platform
    import subprocess

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc")
    code = "from bishtorch import memory; print(memory.retain_freed_memory(), memory.applied())"
    env = {k: v for k, v in __import__("os").environ.items() if k != memory.ENV_VAR}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.split() == ["True", "up_to_32MiB"]

def test_all_blocks_in_a_child_process():
    """``all_blocks`` in a process of its own (it changes the allocator for good): reported, and torch still
    allocates, frees and computes."""
    import subprocess

    code = ("from bishtorch import memory, threads; ok = memory.retain_freed_memory(all_blocks=True); "
            "import torch; x = torch.ones(64, 1 << 20); del x; "  # 256 MB freed and kept
            "print(ok, threads.thread_state()['retain_freed_memory'], float(torch.ones(8).sum()))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[2] == "8.0"
    import platform

    if sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc":
        assert out[:2] == ["True", "all_blocks"]
