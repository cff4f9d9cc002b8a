"""The planning tests run many small tensor ops: one torch thread avoids two threads waiting on each other on a
shared 2-core machine (the results do not depend on it)."""

import pytest

from tests.conftest import one_torch_thread

_one_thread = pytest.fixture(autouse=True, scope="module")(one_torch_thread)
