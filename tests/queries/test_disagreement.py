from __future__ import annotations

import numpy as np
import pytest

from reedrl.errors import ConfigError
from reedrl.queries import make_sampler
from reedrl.queries.disagreement import disagreement_scores

from .conftest import FakeScorer, random_pairs

# Columns are candidates, rows ensemble members. Std over members:
# 0: 0 (all 0.5), 1: 0.327 (0.1, 0.5, 0.9), 2: 0.082, 3: 0.408 (0, 1, 0.5), 4: 0, 5: 0.163.
PROBS = np.array(
    [
        [0.5, 0.1, 0.4, 0.0, 0.9, 0.3],
        [0.5, 0.5, 0.5, 1.0, 0.9, 0.5],
        [0.5, 0.9, 0.6, 0.5, 0.9, 0.7],
    ]
)


def test_scores_are_member_std() -> None:
    np.testing.assert_allclose(disagreement_scores(PROBS), PROBS.std(axis=0))
    np.testing.assert_allclose(disagreement_scores(PROBS)[[0, 3]], [0.0, np.sqrt(1 / 6)])


def test_picks_largest_disagreement_in_order() -> None:
    sampler = make_sampler("disagreement", candidate_multiplier=10)
    assert sampler.candidate_multiplier == 10
    scorer = FakeScorer(PROBS)
    pairs = random_pairs(6, np.random.default_rng(0))
    index = sampler.select(pairs, 3, np.random.default_rng(0), scorer, None)
    assert index.dtype == np.int64
    np.testing.assert_array_equal(index, [3, 1, 5])
    assert scorer.calls == 1


def test_ties_go_to_lower_index() -> None:
    probs = np.array([[0.2, 0.0, 0.2, 0.0], [0.8, 1.0, 0.8, 1.0]])
    index = make_sampler("disagreement").select(
        random_pairs(4, np.random.default_rng(0)),
        3,
        np.random.default_rng(0),
        FakeScorer(probs),
        None,
    )
    np.testing.assert_array_equal(index, [1, 3, 0])


def test_bad_scorer_output_and_sizes() -> None:
    sampler = make_sampler("disagreement")
    pairs = random_pairs(6, np.random.default_rng(0))
    with pytest.raises(ValueError, match="shape"):
        sampler.select(pairs, 2, np.random.default_rng(0), FakeScorer(PROBS[:, :5]), None)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        sampler.select(pairs, 2, np.random.default_rng(0), FakeScorer(PROBS + 0.5), None)
    with pytest.raises(ConfigError, match="num_queries"):
        sampler.select(pairs, 7, np.random.default_rng(0), FakeScorer(PROBS), None)
    with pytest.raises(TypeError, match="scorer"):
        sampler.select(pairs, 2, np.random.default_rng(0), None, None)
