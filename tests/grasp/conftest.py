"""One torch thread for the grasp tests: their tensors are small, and on a shared 2-core CPU the OpenMP pool of
two threads spends more time waiting than computing (about 5x slower here). Restored afterwards."""

import pytest

from tests.conftest import one_torch_thread

_one_thread = pytest.fixture(autouse=True, scope="module")(one_torch_thread)
