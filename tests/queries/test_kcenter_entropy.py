from __future__ import annotations

import numpy as np

from reedrl.queries import make_sampler
from reedrl.queries.entropy import entropy_scores

from .conftest import FakeScorer, brute_force_kcenter, features, pairs_from_obs, random_pairs


def test_restricts_to_highest_entropy_half() -> None:
    xs = np.arange(6, dtype=np.float64)
    candidates = pairs_from_obs(xs[:, None, None], np.zeros((6, 1, 1)))
    labelled = pairs_from_obs(np.zeros((1, 1, 1)), np.zeros((1, 1, 1)))
    # Unanimous members: entropy is high near 0.5. Top half = {0, 1, 3}; far points 4, 5 are confident.
    p = np.array([0.5, 0.45, 0.05, 0.4, 0.01, 0.0])
    probs = np.stack([p, p, p])
    index = make_sampler("kcenter_entropy").select(
        candidates, 2, np.random.default_rng(0), FakeScorer(probs), labelled
    )
    # Farthest from the labelled 0 is 3; then 1 (distance 1) beats 0 (distance 0).
    np.testing.assert_array_equal(index, [3, 1])


def test_matches_kcenter_on_the_top_half() -> None:
    rng = np.random.default_rng(8)
    candidates, labelled = random_pairs(30, rng), random_pairs(4, rng)
    probs = rng.uniform(size=(3, 30))
    index = make_sampler("kcenter_entropy").select(
        candidates, 5, np.random.default_rng(0), FakeScorer(probs), labelled
    )
    top_half = np.sort(np.argsort(-entropy_scores(probs))[:15])
    expected = top_half[brute_force_kcenter(features(candidates)[top_half], features(labelled), 5)]
    np.testing.assert_array_equal(index, expected)
