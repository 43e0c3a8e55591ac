"""Builders shared by the query-sampler tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from reedrl.data.segments import SegmentPairs, Segments


def segments_from_obs(obs: np.ndarray) -> Segments:
    count, length = obs.shape[:2]
    return Segments(
        obs=obs.astype(np.float32),
        actions=np.zeros((count, length, 1), np.float32),
        true_rewards=np.zeros((count, length), np.float32),
        start_indices=np.arange(count, dtype=np.int64),
    )


def pairs_from_obs(first: np.ndarray, second: np.ndarray) -> SegmentPairs:
    """(C, l, obs_dim) observations of each side -> SegmentPairs."""
    return SegmentPairs(segments_from_obs(np.asarray(first)), segments_from_obs(np.asarray(second)))


def random_pairs(
    count: int, rng: np.random.Generator, length: int = 3, obs_dim: int = 2
) -> SegmentPairs:
    return pairs_from_obs(
        rng.normal(size=(count, length, obs_dim)), rng.normal(size=(count, length, obs_dim))
    )


class FakeScorer:
    """Returns fixed (E, C) probabilities and counts its calls."""

    def __init__(self, probs: np.ndarray) -> None:
        self.probs = np.asarray(probs, dtype=np.float64)
        self.calls = 0

    def __call__(self, pairs: SegmentPairs) -> np.ndarray:
        self.calls += 1
        return self.probs


def forbidden_scorer(pairs: SegmentPairs) -> np.ndarray:
    raise AssertionError("this sampler must not call the scorer")


def brute_force_kcenter(
    points: np.ndarray, reference: np.ndarray, num_picks: int, first: int | None = None
) -> list[int]:
    """Textbook greedy farthest-point selection with explicit loops (ties: lower index)."""
    centres = [row for row in reference]
    picks: list[int] = []
    for step in range(num_picks):
        if step == 0 and not centres:
            assert first is not None
            best = first
        else:
            best, best_distance = -1, -1.0
            for index, point in enumerate(points):
                if index in picks:
                    continue
                distance = min(float(np.linalg.norm(point - centre)) for centre in centres)
                if distance > best_distance:
                    best, best_distance = index, distance
        picks.append(best)
        centres.append(points[best])
    return picks


def features(pairs: SegmentPairs) -> np.ndarray:
    count = len(pairs)
    return np.concatenate(
        [pairs.first.obs.reshape(count, -1), pairs.second.obs.reshape(count, -1)], axis=1
    ).astype(np.float64)


@pytest.fixture
def make_rng() -> Callable[[int], np.random.Generator]:
    return np.random.default_rng
