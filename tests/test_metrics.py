import numpy as np
import pytest

from reedrl.errors import ConfigError
from reedrl.metrics import normalized_return


def test_normalized_return_is_the_mean_of_stepwise_ratios():
    returns = np.array([10.0, 50.0, 90.0])
    reference = np.array([20.0, 100.0, 100.0])
    assert normalized_return(returns, reference) == pytest.approx((0.5 + 0.5 + 0.9) / 3)
    # not the ratio of the means (which would be 150 / 220)
    assert normalized_return(returns, reference) != pytest.approx(150 / 220)
    assert normalized_return(reference, reference) == 1.0


def test_normalized_return_rejects_mismatched_or_zero_references():
    with pytest.raises(ConfigError, match="equal length"):
        normalized_return(np.ones(3), np.ones(4))
    with pytest.raises(ConfigError, match="non-zero"):
        normalized_return(np.ones(2), np.array([1.0, 0.0]))
