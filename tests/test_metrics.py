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


def test_normalized_return_on_constructed_curves():
    reference = np.array([100.0, 200.0, 400.0, 800.0])
    assert normalized_return(0.5 * reference, reference) == pytest.approx(0.5)
    # a policy that catches up: ratios 0, 0.5, 1, 1 -> 0.625 (every evaluation point counts equally)
    returns = reference * np.array([0.0, 0.5, 1.0, 1.0])
    assert normalized_return(returns, reference) == pytest.approx(0.625)
    # better than the reference is allowed (the paper reports 1.10 on quadruped)
    assert normalized_return(1.1 * reference, reference) == pytest.approx(1.1)
    assert normalized_return([1.0, 3.0], [2.0, 2.0]) == pytest.approx(1.0)  # lists are fine


@pytest.mark.parametrize(
    "returns,reference,needle",
    [
        (np.ones((2, 3)), np.ones((2, 3)), r"\(2, 3\)"),
        (np.ones(3), np.ones((3, 1)), "equal length"),
        (np.array([]), np.array([]), "non-empty"),
        (np.array(1.0), np.array(1.0), r"\(T,\)"),
        (np.array([1.0, np.nan]), np.ones(2), "returns must be finite"),
        (np.ones(3), np.array([1.0, np.inf, 0.0]), r"t=\[1, 2\]"),
    ],
)
def test_normalized_return_errors_name_the_problem(returns, reference, needle):
    with pytest.raises(ConfigError, match=needle):
        normalized_return(returns, reference)
