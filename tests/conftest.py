import pytest
import torch


@pytest.fixture(autouse=True)
def _single_thread():
    # Tests are small; one thread keeps them deterministic and fast on 2-core CI machines.
    torch.set_num_threads(1)
    yield
