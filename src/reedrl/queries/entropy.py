"""Entropy sampling: the M candidates with the most uncertain predicted preference (B-Pref feed_type 2)."""

from __future__ import annotations

import numpy as np

from reedrl.queries.uncertainty import UncertaintySampler


def _x_log_x(x: np.ndarray) -> np.ndarray:
    """``x log x`` with ``0 log 0 = 0``; the inner where() keeps log(0) warnings away."""
    return np.where(x > 0, x * np.log(np.where(x > 0, x, 1.0)), 0.0)


def binary_entropy(p: np.ndarray) -> np.ndarray:
    """Elementwise ``-(p log p + (1-p) log(1-p))`` in nats; 0 at p in {0, 1}, log 2 at 0.5."""
    return -(_x_log_x(p) + _x_log_x(1.0 - p))


def entropy_scores(probs: np.ndarray) -> np.ndarray:
    """``(E, C)`` member probabilities -> ``(C,)`` mean over members of each member's entropy.

    The mean of the members' entropies, not the entropy of the mean prediction (SPEC.md:
    "mean entropy of that probability"; B-Pref averages per-member entropies).
    """
    return binary_entropy(probs).mean(axis=0)


class EntropySampler(UncertaintySampler):
    """Keeps the ``num_queries`` candidates with the largest mean binary entropy."""

    score = staticmethod(entropy_scores)
