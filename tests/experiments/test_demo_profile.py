"""``--profile demo`` resolves to a spendable few-minute run for every learning algorithm."""

import warnings

import pytest

from reedrl.errors import BudgetWarning
from reedrl.runs.presets import feedback_schedule, resolve_config
from reedrl.runs.train import check_components


@pytest.mark.parametrize("algo", ["pebble", "prefppo"])
@pytest.mark.parametrize("task", ["walker-walk", "button-press"])
def test_demo_profile_spends_its_whole_budget_within_its_steps(algo, task):
    with warnings.catch_warnings():
        warnings.simplefilter("error", BudgetWarning)  # the demo's budget is spent as given
        config = resolve_config(task, algo=algo, profile="demo")
    check_components(config)  # what `reedrl train` checks before it writes anything
    first, every = feedback_schedule(config)
    sessions = -(-config.pebble.feedback // config.pebble.queries_per_session)
    assert config.steps == 20_000 and config.pebble.feedback == 100
    assert first + (sessions - 1) * every < config.steps


def test_demo_profile_keeps_ppo_small():
    config = resolve_config("walker-walk", algo="ppo", profile="demo")
    assert config.steps == 20_000 and config.prefppo.num_envs * config.ppo.n_steps <= 2000
