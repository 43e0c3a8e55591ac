from __future__ import annotations

import numpy as np
import pytest

from reedrl.errors import ConfigError
from reedrl.queries import make_sampler

from .conftest import forbidden_scorer, random_pairs


def test_distinct_in_range_and_never_scores() -> None:
    sampler = make_sampler("uniform", candidate_multiplier=10)
    assert sampler.candidate_multiplier == 1  # uniform ranks nothing, so the loop draws exactly M
    pairs = random_pairs(40, np.random.default_rng(0))
    index = sampler.select(pairs, 25, np.random.default_rng(1), forbidden_scorer, None)
    assert index.dtype == np.int64 and index.shape == (25,)
    assert len(set(index.tolist())) == 25 and index.min() >= 0 and index.max() < 40
    full = sampler.select(pairs, 40, np.random.default_rng(1), forbidden_scorer, None)
    np.testing.assert_array_equal(np.sort(full), np.arange(40))


def test_determinism_per_seed() -> None:
    sampler = make_sampler("uniform")
    pairs = random_pairs(50, np.random.default_rng(0))
    a = sampler.select(pairs, 10, np.random.default_rng(4), forbidden_scorer, None)
    b = sampler.select(pairs, 10, np.random.default_rng(4), forbidden_scorer, None)
    c = sampler.select(pairs, 10, np.random.default_rng(5), forbidden_scorer, None)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_every_candidate_equally_likely() -> None:
    sampler = make_sampler("uniform")
    pairs = random_pairs(10, np.random.default_rng(0))
    rng = np.random.default_rng(9)
    counts = np.zeros(10)
    for _ in range(2000):
        counts[sampler.select(pairs, 3, rng, forbidden_scorer, None)] += 1
    np.testing.assert_allclose(counts / 2000, 0.3, atol=0.04)  # P(picked) = M / C


def test_errors() -> None:
    sampler = make_sampler("uniform")
    pairs = random_pairs(5, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="num_queries"):
        sampler.select(pairs, 6, np.random.default_rng(0), forbidden_scorer, None)
    with pytest.raises(ConfigError, match="num_queries"):
        sampler.select(pairs, 0, np.random.default_rng(0), forbidden_scorer, None)
    with pytest.raises(TypeError, match="Generator"):
        sampler.select(pairs, 2, None, forbidden_scorer, None)
