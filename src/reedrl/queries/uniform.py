"""Uniform sampling: M random pairs (B-Pref feed_type 0; always the first session, SPEC.md)."""

from __future__ import annotations

import numpy as np

from reedrl.data.segments import SegmentPairs
from reedrl.queries.base import PreferenceScorer, check_candidate_multiplier, check_num_queries
from reedrl.utils.rng import require_generator


class UniformSampler:
    """Picks ``num_queries`` distinct candidates uniformly at random; never calls the scorer.

    ``candidate_multiplier`` is accepted so that the loop can build every sampler the same
    way, but uniform sampling has nothing to rank, so the loop draws exactly M pairs (1).
    """

    candidate_multiplier: int = 1

    def __init__(self, candidate_multiplier: int = 1) -> None:
        check_candidate_multiplier(candidate_multiplier)  # still reject nonsense values

    def select(
        self,
        candidates: SegmentPairs,
        num_queries: int,
        rng: np.random.Generator,
        scorer: PreferenceScorer | None = None,
        labelled: SegmentPairs | None = None,
    ) -> np.ndarray:
        """``(num_queries,)`` distinct int64 indices, uniform without replacement."""
        rng = require_generator(rng, "UniformSampler.select")
        num_queries = check_num_queries(num_queries, len(candidates))
        return rng.choice(len(candidates), size=num_queries, replace=False).astype(np.int64)
