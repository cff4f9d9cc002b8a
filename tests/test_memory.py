"""The process memory policy (bishtorch.memory)."""

import sys

import pytest

from bishtorch import memory


def test_opt_out(monkeypatch):
    monkeypatch.setenv(memory.ENV_VAR, "default")
    assert memory.retain_freed_memory() is False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_applies_on_glibc(monkeypatch):
    monkeypatch.delenv(memory.ENV_VAR, raising=False)
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("not glibc")
    assert memory.retain_freed_memory() is True and memory.applied()
