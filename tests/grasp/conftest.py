"""One torch thread for the grasp tests: their tensors are small, and on a shared 2-core CPU the OpenMP pool of
two threads spends more time waiting than computing (about 5x slower here). Restored afterwards."""

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)
