"""The planning tests run many small tensor ops: one torch thread avoids two threads waiting on each other on a
shared 2-core machine (the results do not depend on it)."""

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
