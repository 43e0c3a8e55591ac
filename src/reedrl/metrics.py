"""Evaluation metrics (paper Eq. 6; SPEC.md "Metrics")."""

from __future__ import annotations

import numpy as np

from reedrl.errors import ConfigError


def normalized_return(returns: np.ndarray, reference_returns: np.ndarray) -> float:
    """Mean over evaluation points t of ``returns[t] / reference_returns[t]`` (paper Eq. 6).

    ``returns``: ``(T,)`` ground-truth returns of the policy trained on the learned reward;
    ``reference_returns``: ``(T,)`` those of SAC trained on the ground-truth reward, at the same
    evaluation steps (the report passes the mean over the reference seeds). This is the mean of
    the step-wise ratios, not the ratio of the mean returns.
    """
    returns = np.asarray(returns, dtype=np.float64)
    reference = np.asarray(reference_returns, dtype=np.float64)
    if returns.ndim != 1 or reference.ndim != 1 or returns.shape != reference.shape or returns.size == 0:
        raise ConfigError(
            "normalized_return needs two non-empty (T,) arrays of equal length, "
            f"got returns {returns.shape} and reference_returns {reference.shape}"
        )
    if not np.all(np.isfinite(returns)):
        raise ConfigError(f"normalized_return: returns must be finite, got non-finite values at t={np.flatnonzero(~np.isfinite(returns)).tolist()}")
    bad = (reference == 0) | ~np.isfinite(reference)
    if np.any(bad):
        raise ConfigError(
            f"normalized_return: reference returns must be finite and non-zero at every step, not at t={np.flatnonzero(bad).tolist()}"
        )
    return float(np.mean(returns / reference))
