import pytest
import torch

from reedrl.utils.threads import torch_threads


def test_torch_threads_sets_and_restores_the_count_even_on_error():
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with torch_threads(1):
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        with pytest.raises(RuntimeError), torch_threads(1):
            raise RuntimeError("inside")
        assert torch.get_num_threads() == 2
        with torch_threads(2):  # already the count: untouched
            assert torch.get_num_threads() == 2
        with pytest.raises(ValueError, match="count must be >= 1"), torch_threads(0):
            pass
    finally:
        torch.set_num_threads(before)
