from __future__ import annotations

import numpy as np
import pytest

from reedrl import registry
from reedrl.errors import ConfigError, UnknownNameError
from reedrl.queries import QuerySampler, make_sampler

from .conftest import FakeScorer, random_pairs

NAMES = ["uniform", "disagreement", "entropy", "kcenter", "kcenter_disagreement", "kcenter_entropy"]


def test_registry_names() -> None:
    assert sorted(registry.names("sampler")) == sorted(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_every_sampler_returns_distinct_valid_indices(name: str) -> None:
    sampler = make_sampler(name, candidate_multiplier=4)
    assert isinstance(sampler, QuerySampler)
    assert sampler.candidate_multiplier == (1 if name == "uniform" else 4)
    rng = np.random.default_rng(0)
    candidates, labelled = random_pairs(20, rng), random_pairs(3, rng)
    index = sampler.select(
        candidates, 5, np.random.default_rng(1), FakeScorer(rng.uniform(size=(3, 20))), labelled
    )
    assert index.dtype == np.int64 and index.shape == (5,)
    assert len(set(index.tolist())) == 5 and 0 <= index.min() and index.max() < 20
    again = sampler.select(
        candidates, 5, np.random.default_rng(1), FakeScorer(rng.uniform(size=(3, 20))), labelled
    )
    if name in ("uniform", "kcenter"):  # independent of the scores: same rng, same picks
        np.testing.assert_array_equal(index, again)


def test_unknown_sampler_lists_choices() -> None:
    with pytest.raises(
        UnknownNameError, match="unknown sampler 'random'.*disagreement, entropy, kcenter"
    ):
        make_sampler("random")


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_bad_candidate_multiplier(name: str, bad: object) -> None:
    with pytest.raises(ConfigError, match="candidate_multiplier"):
        make_sampler(name, candidate_multiplier=bad)
