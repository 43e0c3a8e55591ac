from __future__ import annotations

import numpy as np
import pytest

from reedrl.queries import make_sampler
from reedrl.queries.kcenter import kcenter_greedy, pair_features

from .conftest import brute_force_kcenter, features, forbidden_scorer, pairs_from_obs, random_pairs


def test_pair_features_concatenate_both_segments_states() -> None:
    first = np.arange(12, dtype=np.float64).reshape(2, 3, 2)
    second = -first
    got = pair_features(pairs_from_obs(first, second))
    assert got.shape == (2, 12)
    np.testing.assert_array_equal(got[1], np.concatenate([first[1].ravel(), second[1].ravel()]))


def test_hand_built_example() -> None:
    # l = 1 and obs_dim = 1, so each pair is the 2-D point (first obs, second obs).
    points = np.array([[0, 0], [1, 0], [10, 0], [10, 1], [5, 5]], dtype=np.float64)
    candidates = pairs_from_obs(points[:, :1, None], points[:, 1:, None])
    labelled = pairs_from_obs(np.zeros((1, 1, 1)), np.zeros((1, 1, 1)))
    sampler = make_sampler("kcenter")
    index = sampler.select(candidates, 3, np.random.default_rng(0), forbidden_scorer, labelled)
    # Farthest from (0,0): (10,1). Then (5,5) at sqrt(41) from (10,1). Then (1,0) and (10,0)
    # tie at distance 1: the lower index wins.
    np.testing.assert_array_equal(index, [3, 4, 1])


@pytest.mark.parametrize("seed", range(4))
def test_matches_brute_force_with_labelled(seed: int) -> None:
    rng = np.random.default_rng(seed)
    candidates, labelled = random_pairs(30, rng), random_pairs(6, rng)
    index = make_sampler("kcenter").select(
        candidates, 8, np.random.default_rng(0), forbidden_scorer, labelled
    )
    expected = brute_force_kcenter(features(candidates), features(labelled), 8)
    np.testing.assert_array_equal(index, expected)


def test_matches_brute_force_without_labelled_and_is_seeded() -> None:
    candidates = random_pairs(25, np.random.default_rng(11))
    sampler = make_sampler("kcenter")
    a = sampler.select(candidates, 6, np.random.default_rng(3), forbidden_scorer, None)
    b = sampler.select(candidates, 6, np.random.default_rng(3), forbidden_scorer, None)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(
        a, brute_force_kcenter(features(candidates), np.empty((0, 12)), 6, first=int(a[0]))
    )
    firsts = {
        int(sampler.select(candidates, 1, np.random.default_rng(s), forbidden_scorer, None)[0])
        for s in range(20)
    }
    assert len(firsts) > 1  # the first centre is random when nothing is labelled


def test_large_labelled_set_is_blocked_correctly(monkeypatch: pytest.MonkeyPatch) -> None:
    # Force many small distance blocks; the result must not change.
    import reedrl.queries.kcenter as kcenter

    rng = np.random.default_rng(5)
    points, reference = rng.normal(size=(20, 4)), rng.normal(size=(50, 4))
    expected = kcenter_greedy(points, reference, 5, np.random.default_rng(0))
    monkeypatch.setattr(kcenter, "_BLOCK_ENTRIES", 7)
    np.testing.assert_array_equal(
        kcenter_greedy(points, reference, 5, np.random.default_rng(0)), expected
    )
    np.testing.assert_array_equal(expected, brute_force_kcenter(points, reference, 5))
    # Labelled pairs are converted block by block too.
    candidates, labelled = random_pairs(15, rng), random_pairs(40, rng)
    index = make_sampler("kcenter").select(
        candidates, 4, np.random.default_rng(0), forbidden_scorer, labelled
    )
    np.testing.assert_array_equal(
        index, brute_force_kcenter(features(candidates), features(labelled), 4)
    )


def test_duplicates_still_give_distinct_picks() -> None:
    candidates = pairs_from_obs(np.ones((6, 2, 1)), np.ones((6, 2, 1)))
    index = make_sampler("kcenter").select(
        candidates, 6, np.random.default_rng(0), forbidden_scorer, candidates
    )
    np.testing.assert_array_equal(np.sort(index), np.arange(6))


def test_labelled_dimension_mismatch() -> None:
    with pytest.raises(ValueError, match="reference"):
        make_sampler("kcenter").select(
            random_pairs(5, np.random.default_rng(0)),
            2,
            np.random.default_rng(0),
            forbidden_scorer,
            random_pairs(2, np.random.default_rng(0), obs_dim=3),
        )
