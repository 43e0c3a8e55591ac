import numpy as np
import pytest
import torch

from reedrl.utils.running_stats import RunningMeanStd


def test_hand_computed_two_batches():
    stats = RunningMeanStd()
    stats.update(torch.tensor([1.0, 2.0, 3.0]))
    stats.update(torch.tensor([4.0]))
    # values 1..4: mean 2.5, population variance 1.25
    assert stats.count == 4
    assert stats.mean.item() == pytest.approx(2.5, abs=1e-12)
    assert stats.var.item() == pytest.approx(1.25, abs=1e-12)


def test_equals_numpy_over_all_values_seen():
    rng = np.random.default_rng(0)
    stats = RunningMeanStd(shape=(3,))
    seen = []
    # Uneven batch sizes (including 1 and 0) and a large offset, where a naive sum of squares
    # in float32 -- or B-Pref's "mean + delta + n / N" -- would be far off.
    for n in (7, 1, 0, 50, 3, 200):
        x = rng.normal(loc=1e4, scale=[1.0, 2.0, 0.5], size=(n, 3)).astype(np.float32)
        seen.append(x)
        stats.update(torch.from_numpy(x))
    everything = np.concatenate(seen).astype(np.float64)
    np.testing.assert_allclose(stats.mean.numpy(), everything.mean(0), rtol=0, atol=1e-9)
    np.testing.assert_allclose(stats.std.numpy(), everything.std(0), rtol=1e-10)
    assert stats.count == len(everything)


def test_state_dict_roundtrip_continues_identically():
    rng = np.random.default_rng(1)
    a, b = RunningMeanStd(), RunningMeanStd()
    a.update(torch.from_numpy(rng.normal(size=20)))
    b.load_state_dict(a.state_dict())
    more = torch.from_numpy(rng.normal(size=5))
    a.update(more)
    b.update(more)
    assert a.count == b.count == 25
    assert torch.equal(a.mean, b.mean) and torch.equal(a.m2, b.m2)


def test_undefined_before_update_and_shape_checked():
    stats = RunningMeanStd(shape=(2,))
    with pytest.raises(RuntimeError, match="before the first update"):
        _ = stats.std
    with pytest.raises(ValueError, match=r"rows of shape \(2,\)"):
        stats.update(torch.zeros(4, 3))
