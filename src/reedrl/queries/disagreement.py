"""Disagreement sampling: the M candidates whose ensemble members disagree most (B-Pref feed_type 1).

The paper uses it for every experiment (Appendix "Disagreement Sampling").
"""

from __future__ import annotations

import numpy as np

from reedrl.data.segments import SegmentPairs
from reedrl.queries.base import (
    PreferenceScorer,
    check_candidate_multiplier,
    check_num_queries,
    score_probabilities,
    top_k,
)
from reedrl.utils.rng import require_generator


def disagreement_scores(probs: np.ndarray) -> np.ndarray:
    """``(E, C)`` member probabilities -> ``(C,)`` std over members (ddof 0, as B-Pref)."""
    return probs.std(axis=0)


class DisagreementSampler:
    """Keeps the ``num_queries`` candidates with the largest std over members of P(first > second)."""

    def __init__(self, candidate_multiplier: int = 10) -> None:
        # 10 candidates per query: B-Pref ``large_batch`` (SPEC.md "Query selection").
        self.candidate_multiplier = check_candidate_multiplier(candidate_multiplier)

    def select(
        self,
        candidates: SegmentPairs,
        num_queries: int,
        rng: np.random.Generator,
        scorer: PreferenceScorer,
        labelled: SegmentPairs | None = None,
    ) -> np.ndarray:
        """``(num_queries,)`` int64 indices, most disagreed first; ties go to the lower index."""
        require_generator(rng, "DisagreementSampler.select")
        num_queries = check_num_queries(num_queries, len(candidates))
        return top_k(disagreement_scores(score_probabilities(scorer, candidates)), num_queries)
