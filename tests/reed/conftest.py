from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(autouse=True)
def _single_thread() -> Iterator[None]:
    """These tests use tiny tensors: with two OpenMP threads on a busy 2-core machine every
    op can wait a scheduler time slice for the second thread (measured 0.6 s -> 17 s)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
