"""Disagreement sampling: the M candidates whose ensemble members disagree most (B-Pref feed_type 1).

The paper uses it for every experiment (Appendix "Disagreement Sampling").
"""

from __future__ import annotations

import numpy as np

from reedrl.queries.uncertainty import UncertaintySampler


def disagreement_scores(probs: np.ndarray) -> np.ndarray:
    """``(E, C)`` member probabilities -> ``(C,)`` std over members (ddof 0, as B-Pref)."""
    return probs.std(axis=0)


class DisagreementSampler(UncertaintySampler):
    """Keeps the ``num_queries`` candidates with the largest std over members of P(first > second)."""

    score = staticmethod(disagreement_scores)
