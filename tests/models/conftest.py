"""World-model tests run on one torch thread: their tensors are tiny, and on a 2-core machine where another
job holds a core, two threads make every op wait for the busy one (10x slower, measured)."""

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
