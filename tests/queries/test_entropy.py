from __future__ import annotations

import warnings

import numpy as np

from reedrl.queries import make_sampler
from reedrl.queries.entropy import binary_entropy, entropy_scores

from .conftest import FakeScorer, random_pairs


def test_binary_entropy_values() -> None:
    p = np.array([0.0, 1.0, 0.5, 0.25])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no log(0) warnings
        h = binary_entropy(p)
    expected_quarter = -(0.25 * np.log(0.25) + 0.75 * np.log(0.75))
    np.testing.assert_allclose(h, [0.0, 0.0, np.log(2), expected_quarter])


def test_mean_of_member_entropies_not_entropy_of_mean() -> None:
    # Candidate 0: confident members that disagree; the mean is 0.5 (entropy of mean = log 2),
    # but the mean of the members' entropies is small. Candidate 1: all members unsure (0.3).
    # Candidate 2: all confident and agreeing.
    probs = np.array([[0.01, 0.3, 0.99], [0.99, 0.3, 0.99], [0.5, 0.3, 0.98]])
    scores = entropy_scores(probs)
    np.testing.assert_allclose(scores, binary_entropy(probs).mean(axis=0))
    assert scores[1] > scores[0] > scores[2]
    index = make_sampler("entropy").select(
        random_pairs(3, np.random.default_rng(0)),
        2,
        np.random.default_rng(0),
        FakeScorer(probs),
        None,
    )
    np.testing.assert_array_equal(index, [1, 0])


def test_entropy_differs_from_disagreement() -> None:
    # Unanimous 0.5 maximises entropy but has zero disagreement.
    probs = np.array([[0.5, 0.0, 0.9], [0.5, 1.0, 0.9]])
    pairs = random_pairs(3, np.random.default_rng(0))
    rng = np.random.default_rng(0)
    assert make_sampler("entropy").select(pairs, 1, rng, FakeScorer(probs), None)[0] == 0
    assert make_sampler("disagreement").select(pairs, 1, rng, FakeScorer(probs), None)[0] == 1
