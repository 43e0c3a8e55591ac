"""What the uncertainty samplers share: rank candidates by a score of the ensemble's
probabilities, keep the top M, or keep the top half and cover it with k-center."""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import numpy as np

from reedrl.data.segments import SegmentPairs
from reedrl.queries.base import (
    PreferenceScorer,
    check_candidate_multiplier,
    check_num_queries,
    score_probabilities,
    top_k,
)
from reedrl.queries.kcenter import kcenter_on_top_half
from reedrl.utils.rng import require_generator

ScoreFunction = Callable[[np.ndarray], np.ndarray]
"""``(E, C)`` member probabilities -> ``(C,)`` uncertainty scores (larger = more informative)."""


class UncertaintySampler:
    """Base of the score-ranked samplers; a subclass names its ``score`` and whether it
    ``covers_top_half`` (k-center over the better-scored half, B-Pref feed_type 4/5)."""

    score: ClassVar[ScoreFunction]
    covers_top_half: ClassVar[bool] = False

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
        """``(num_queries,)`` distinct int64 indices: best-scored first (ties to the lower
        index), or in k-center pick order when covering the top half."""
        require_generator(rng, f"{type(self).__name__}.select")
        num_queries = check_num_queries(num_queries, len(candidates))
        scores = type(self).score(score_probabilities(scorer, candidates))
        if self.covers_top_half:
            return kcenter_on_top_half(candidates, scores, num_queries, rng, labelled)
        return top_k(scores, num_queries)
