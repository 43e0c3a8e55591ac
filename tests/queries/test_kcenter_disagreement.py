from __future__ import annotations

import numpy as np

from reedrl.queries import make_sampler

from .conftest import FakeScorer, brute_force_kcenter, features, pairs_from_obs, random_pairs


def spread_candidates() -> tuple:
    """10 candidates on a line at 0, 1, ..., 9 (pair features (x, 0)); labelled query at 0."""
    xs = np.arange(10, dtype=np.float64)
    candidates = pairs_from_obs(xs[:, None, None], np.zeros((10, 1, 1)))
    labelled = pairs_from_obs(np.zeros((1, 1, 1)), np.zeros((1, 1, 1)))
    return candidates, labelled


def test_restricts_to_most_disagreed_half() -> None:
    candidates, labelled = spread_candidates()
    # Disagreement is high for the candidates near the labelled one (0..4), zero for 5..9;
    # plain k-center would pick the far point 9 first.
    spread = np.array([0.5, 0.45, 0.4, 0.35, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
    probs = np.stack([0.5 - spread, 0.5 + spread])
    rng = np.random.default_rng(0)
    assert make_sampler("kcenter").select(candidates, 1, rng, FakeScorer(probs), labelled)[0] == 9
    index = make_sampler("kcenter_disagreement").select(
        candidates, 2, rng, FakeScorer(probs), labelled
    )
    # Top half = {0..4}; farthest from 0 is 4, then from {0, 4} it is 2.
    np.testing.assert_array_equal(index, [4, 2])


def test_matches_kcenter_on_the_top_half() -> None:
    rng = np.random.default_rng(7)
    candidates, labelled = random_pairs(40, rng), random_pairs(5, rng)
    probs = rng.uniform(size=(3, 40))
    index = make_sampler("kcenter_disagreement").select(
        candidates, 6, np.random.default_rng(0), FakeScorer(probs), labelled
    )
    top_half = np.sort(np.argsort(-probs.std(axis=0))[:20])
    assert set(index.tolist()) <= set(top_half.tolist())
    expected = top_half[brute_force_kcenter(features(candidates)[top_half], features(labelled), 6)]
    np.testing.assert_array_equal(index, expected)


def test_small_candidate_sets_keep_at_least_m() -> None:
    # Multiplier 1: C == M, the "top half" must still hold M candidates.
    candidates = random_pairs(4, np.random.default_rng(0))
    probs = np.random.default_rng(1).uniform(size=(3, 4))
    index = make_sampler("kcenter_disagreement", candidate_multiplier=1).select(
        candidates, 4, np.random.default_rng(0), FakeScorer(probs), candidates
    )
    np.testing.assert_array_equal(np.sort(index), np.arange(4))
