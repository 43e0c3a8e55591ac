"""The query-sampler interface and the helpers its implementations share (SPEC.md "Query selection")."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from reedrl.data.segments import SegmentPairs
from reedrl.errors import ConfigError

PreferenceScorer = Callable[[SegmentPairs], np.ndarray]
"""``C`` candidate pairs -> ``(E, C)`` per-ensemble-member probability that the first segment
is preferred (the reward model's Bradley-Terry prediction)."""


@runtime_checkable
class QuerySampler(Protocol):
    """Chooses which ``num_queries`` of ``C`` candidate pairs the teacher labels."""

    candidate_multiplier: int
    """The loop draws ``num_queries * candidate_multiplier`` candidate pairs (uniform: 1)."""

    def select(
        self,
        candidates: SegmentPairs,
        num_queries: int,
        rng: np.random.Generator,
        scorer: PreferenceScorer,
        labelled: SegmentPairs | None,
    ) -> np.ndarray:
        """Return ``(num_queries,)`` distinct int64 indices into ``candidates``.

        ``labelled``: the queries labelled so far (k-center measures distances to them).
        """
        ...


def check_num_queries(num_queries: int, num_candidates: int) -> int:
    """Validate M against C and return it as an int."""
    if (
        isinstance(num_queries, bool)
        or not isinstance(num_queries, (int, np.integer))
        or num_queries <= 0
    ):
        raise ConfigError(f"num_queries must be a positive int, got {num_queries!r}")
    if num_queries > num_candidates:
        raise ConfigError(
            f"num_queries ({num_queries}) exceeds the number of candidate pairs ({num_candidates})"
        )
    return int(num_queries)


def check_candidate_multiplier(candidate_multiplier: int) -> int:
    """Validate the candidate multiplier (B-Pref ``large_batch``) and return it as an int."""
    if (
        isinstance(candidate_multiplier, bool)
        or not isinstance(candidate_multiplier, (int, np.integer))
        or candidate_multiplier < 1
    ):
        raise ConfigError(f"candidate_multiplier must be an int >= 1, got {candidate_multiplier!r}")
    return int(candidate_multiplier)


def score_probabilities(scorer: PreferenceScorer | None, candidates: SegmentPairs) -> np.ndarray:
    """Call ``scorer`` and check its output: ``(E, C)`` finite probabilities in [0, 1], float64."""
    if scorer is None:
        raise TypeError(
            "this sampler needs a scorer (the reward ensemble's preference probabilities)"
        )
    probs = np.asarray(scorer(candidates), dtype=np.float64)
    if probs.ndim != 2 or probs.shape[1] != len(candidates):
        raise ValueError(
            f"scorer must return (E, C={len(candidates)}) probabilities, got shape {probs.shape}"
        )
    if not (np.isfinite(probs).all() and (probs >= 0).all() and (probs <= 1).all()):
        raise ValueError("scorer must return finite probabilities in [0, 1]")
    return probs


def top_k(scores: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` largest ``(C,)`` scores, best first; ties go to the lower index."""
    return np.argsort(-scores, kind="stable")[:k].astype(np.int64)
