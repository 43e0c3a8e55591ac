"""K-center + entropy: top half of candidates by mean entropy, then k-center (B-Pref feed_type 5)."""

from __future__ import annotations

import numpy as np

from reedrl.data.segments import SegmentPairs
from reedrl.queries.base import (
    PreferenceScorer,
    check_candidate_multiplier,
    check_num_queries,
    score_probabilities,
)
from reedrl.queries.entropy import entropy_scores
from reedrl.queries.kcenter import kcenter_on_top_half
from reedrl.utils.rng import require_generator


class KCenterEntropySampler:
    """Keeps the higher-entropy half of the candidates, then covers it with k-center."""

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
        """``(num_queries,)`` distinct int64 indices in k-center pick order."""
        require_generator(rng, "KCenterEntropySampler.select")
        num_queries = check_num_queries(num_queries, len(candidates))
        scores = entropy_scores(score_probabilities(scorer, candidates))
        return kcenter_on_top_half(candidates, scores, num_queries, rng, labelled)
