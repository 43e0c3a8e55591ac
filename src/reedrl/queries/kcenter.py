"""K-center sampling: greedy farthest-point coverage of segment-state space (B-Pref feed_type 3).

A pair is the concatenation of both segments' observations, flattened (states only, no
actions; SPEC.md "Query selection"). Each pick is the candidate farthest (Euclidean) from its
nearest neighbour among the already-labelled queries and the picks so far. A running
min-distance vector makes the greedy loop O(M * C * D) instead of B-Pref's recomputation of
all distances at every pick.
"""

from __future__ import annotations

import numpy as np

from reedrl.data.segments import SegmentPairs
from reedrl.queries.base import PreferenceScorer, check_candidate_multiplier, check_num_queries
from reedrl.utils.rng import require_generator

# Candidate x reference distance blocks are computed this many entries at a time, so that the
# labelled set (up to the whole feedback budget, 20k in MetaWorld) never needs a C x L matrix.
_BLOCK_ENTRIES = 1 << 22


def pair_features(pairs: SegmentPairs, rows: slice = slice(None)) -> np.ndarray:
    """``C`` pairs -> ``(C, 2 * l * obs_dim)`` float64: first then second segment's obs, flattened.

    ``rows`` restricts to a slice of pairs without converting the others (for blocked distances).
    """
    count = len(pairs)
    return np.concatenate(
        [pairs.first.obs.reshape(count, -1)[rows], pairs.second.obs.reshape(count, -1)[rows]],
        axis=1,
    ).astype(np.float64)


def _squared_distance_to_nearest(
    points: np.ndarray, reference: np.ndarray | SegmentPairs
) -> np.ndarray:
    """``(C, D)`` points, ``L`` reference rows -> ``(C,)`` squared distance to the nearest reference.

    ``reference`` is an ``(L, D)`` array or the labelled pairs themselves; pairs are converted
    to float64 features one block at a time, so a 20k-query labelled set never exists as one
    ``(L, D)`` float64 copy.
    """
    nearest = np.full(points.shape[0], np.inf)
    point_sq = np.einsum("cd,cd->c", points, points)
    block = max(1, _BLOCK_ENTRIES // max(1, points.shape[0], points.shape[1]))
    for start in range(0, len(reference), block):
        rows = slice(start, start + block)
        if isinstance(reference, SegmentPairs):
            ref = pair_features(reference, rows)
        else:
            ref = np.asarray(reference[rows], dtype=np.float64)
        # |x - y|^2 = |x|^2 + |y|^2 - 2 x.y: one BLAS matmul per block; float64 keeps the
        # cancellation error far below any distance that could change a pick.
        sq = point_sq[:, None] + np.einsum("ld,ld->l", ref, ref)[None, :] - 2.0 * points @ ref.T
        np.minimum(nearest, sq.min(axis=1), out=nearest)
    return np.maximum(nearest, 0.0)


def _reference_shape(reference: np.ndarray | SegmentPairs) -> tuple[int, ...]:
    if isinstance(reference, SegmentPairs):
        first, second = reference.first.obs, reference.second.obs
        return (len(reference), int(np.prod(first.shape[1:])) + int(np.prod(second.shape[1:])))
    return reference.shape


def kcenter_greedy(
    points: np.ndarray,
    reference: np.ndarray | SegmentPairs,
    num_picks: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Greedy farthest-point selection.

    points: ``(C, D)`` candidates; reference: ``(L, D)`` centres already chosen (L may be 0),
    or labelled pairs whose :func:`pair_features` are the centres. Returns ``(num_picks,)``
    distinct int64 indices into ``points`` in pick order. Each pick maximises the distance to
    the nearest of ``reference`` and the earlier picks (ties: the lower index). With no
    reference the first pick is uniform (``rng``); in the PEBBLE loop the labelled set is
    never empty here because the first session is uniform (SPEC.md).
    """
    rng = require_generator(rng, "kcenter_greedy")
    shape = _reference_shape(reference)
    if len(shape) != 2 or shape[1] != points.shape[1]:
        raise ValueError(f"reference must be (L, {points.shape[1]}), got {shape}")
    if not 0 < num_picks <= points.shape[0]:
        raise ValueError(f"num_picks must be in [1, {points.shape[0]}], got {num_picks}")
    min_sq = _squared_distance_to_nearest(points, reference)
    picks = np.empty(num_picks, dtype=np.int64)
    for i in range(num_picks):
        if i == 0 and shape[0] == 0:
            pick = int(rng.integers(points.shape[0]))
        else:
            pick = int(np.argmax(min_sq))
        picks[i] = pick
        diff = points - points[pick]
        np.minimum(min_sq, np.einsum("cd,cd->c", diff, diff), out=min_sq)
        min_sq[pick] = -np.inf  # never again, even if duplicates leave every distance at 0
    return picks


def kcenter_select(
    candidates: SegmentPairs,
    pool: np.ndarray,
    num_queries: int,
    rng: np.random.Generator,
    labelled: SegmentPairs | None,
) -> np.ndarray:
    """K-center over ``candidates[pool]`` (``pool``: int64 indices) -> indices into ``candidates``."""
    points = pair_features(candidates)[pool]
    reference = np.empty((0, points.shape[1])) if labelled is None else labelled
    return pool[kcenter_greedy(points, reference, num_queries, rng)]


def kcenter_on_top_half(
    candidates: SegmentPairs,
    scores: np.ndarray,
    num_queries: int,
    rng: np.random.Generator,
    labelled: SegmentPairs | None,
) -> np.ndarray:
    """Keep the top half of candidates by ``(C,)`` uncertainty ``scores``, then k-center to M.

    B-Pref keeps ``int(C * 0.5)``; we keep at least M so that a multiplier below 2 still works.
    The kept pool is put back in candidate order so that k-center ties break as in plain k-center.
    """
    keep = max(num_queries, len(candidates) // 2)
    pool = np.sort(np.argsort(-scores, kind="stable")[:keep]).astype(np.int64)
    return kcenter_select(candidates, pool, num_queries, rng, labelled)


class KCenterSampler:
    """Greedy k-center on flattened segment states; never calls the scorer."""

    def __init__(self, candidate_multiplier: int = 10) -> None:
        # 10 candidates per query: B-Pref ``large_batch`` (SPEC.md "Query selection").
        self.candidate_multiplier = check_candidate_multiplier(candidate_multiplier)

    def select(
        self,
        candidates: SegmentPairs,
        num_queries: int,
        rng: np.random.Generator,
        scorer: PreferenceScorer | None = None,
        labelled: SegmentPairs | None = None,
    ) -> np.ndarray:
        """``(num_queries,)`` distinct int64 indices in pick order."""
        require_generator(rng, "KCenterSampler.select")
        num_queries = check_num_queries(num_queries, len(candidates))
        return kcenter_select(
            candidates, np.arange(len(candidates), dtype=np.int64), num_queries, rng, labelled
        )
