"""One torch thread for the task tests (many small tensor ops on a shared CPU; results do not depend on it)."""

import pytest

from tests.conftest import one_torch_thread

_one_thread = pytest.fixture(autouse=True, scope="module")(one_torch_thread)
