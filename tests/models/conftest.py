"""World-model tests run on one torch thread: their tensors are tiny, and on a 2-core machine where another
job holds a core, two threads make every op wait for the busy one (10x slower, measured)."""

import pytest


@pytest.fixture(autouse=True)
def _one_thread(one_torch_thread):
    """Every model test on one torch thread (tests/conftest.py)."""
