"""Test options: ``--device {cpu,cuda,all}`` drives the ``device`` fixture (CUDA skipped when absent)."""

import numpy as np
import pytest
import torch

from bishtorch import paths


def pytest_addoption(parser):
    parser.addoption("--device", default="cpu", choices=["cpu", "cuda", "all"],
                     help="device(s) for device-parametrised tests")


def pytest_generate_tests(metafunc):
    if "device" in metafunc.fixturenames:
        opt = metafunc.config.getoption("--device")
        devices = ["cpu", "cuda"] if opt == "all" else [opt]
        metafunc.parametrize("device", devices, indirect=True)


@pytest.fixture
def device(request):
    name = request.param
    if name == "cuda" and not torch.cuda.is_available():
        pytest.skip("CUDA not available")
    return torch.device(name)


def one_torch_thread():
    """Generator of a fixture that runs its tests with one torch thread and restores the count afterwards: for
    test modules of many small tensor ops, where two threads on a shared 2-core CPU mostly wait on each other
    (results do not depend on it). Use as ``_one_thread = pytest.fixture(autouse=True, scope="module")(
    one_torch_thread)``."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    np.random.seed(0)


@pytest.fixture(scope="session")
def golden_root():
    root = paths.golden_dir()
    if not root.is_dir():
        pytest.skip(f"golden vectors not found at {root}")
    return root


@pytest.fixture(scope="session")
def psb_root():
    root = paths.psb_dir()
    if not root.exists():
        pytest.skip(f"PSB data not found at {root}")
    return root
