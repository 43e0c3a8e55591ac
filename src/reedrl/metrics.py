"""Evaluation metrics (paper Eq. 6; SPEC.md "Metrics")."""

from __future__ import annotations

import numpy as np

from reedrl.errors import ConfigError


def normalized_return(returns: np.ndarray, reference_returns: np.ndarray) -> float:
    """Mean over evaluation points t of ``returns[t] / reference_returns[t]`` (paper Eq. 6).

    ``returns``: ``(T,)`` ground-truth returns of the policy trained on the learned reward;
    ``reference_returns``: ``(T,)`` those of SAC trained on the ground-truth reward, at the same
    evaluation steps (the report passes the mean over the reference seeds).
    """
    returns = np.asarray(returns, dtype=np.float64)
    reference = np.asarray(reference_returns, dtype=np.float64)
    if returns.ndim != 1 or returns.shape != reference.shape or returns.size == 0:
        raise ConfigError(
            f"normalized_return needs two non-empty (T,) arrays of equal length, got {returns.shape} and {reference.shape}"
        )
    if np.any(reference == 0) or not np.all(np.isfinite(reference)):
        raise ConfigError("normalized_return: reference returns must be finite and non-zero at every step")
    return float(np.mean(returns / reference))
