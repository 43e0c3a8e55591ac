import json

import pytest

from reedrl.errors import ConfigError, UnknownNameError
from reedrl.experiments.config import RunConfig, parse_override
from reedrl.experiments.presets import QUERIES_PER_SESSION, TASK_PRESETS, resolve_config


def test_presets_follow_the_paper_tables():
    walker = resolve_config("walker-walk")
    assert walker.task == "dmc/walker-walk"
    assert (walker.sac.hidden_units, walker.sac.hidden_layers, walker.sac.batch_size) == (1024, 2, 512)
    assert walker.sac.actor_lr == 5e-4 and walker.steps == 500_000
    assert (walker.pebble.feedback, walker.pebble.queries_per_session, walker.pebble.session_every) == (500, 50, 20_000)
    assert resolve_config("cheetah-run").sac.critic_lr == 1e-3
    quadruped = resolve_config("dmc/quadruped-walk")
    assert (quadruped.sac.actor_lr, quadruped.steps, quadruped.pebble.session_every) == (1e-4, 1_000_000, 30_000)
    button = resolve_config("button-press")
    assert button.task == "metaworld/button-press-v3"
    assert (button.sac.hidden_units, button.sac.hidden_layers, button.sac.batch_size) == (256, 3, 1024)
    assert (button.pebble.segment_length, button.pebble.session_every, button.pebble.feedback) == (25, 5000, 10_000)
    assert resolve_config("metaworld/sweep-into-v3").steps == 1_000_000
    assert len(TASK_PRESETS) == 9


@pytest.mark.parametrize("suite,task", [("dmc", "walker-walk"), ("metaworld", "door-open")])
def test_feedback_amount_selects_queries_per_session(suite, task):
    for budget, m in QUERIES_PER_SESSION[suite].items():
        config = resolve_config(task, overrides={"pebble.feedback": budget})
        assert config.pebble.queries_per_session == m
        # the paper sets M so that feedback always ends at the same episode
        assert config.pebble.num_sessions == budget // m + (budget % m > 0)


def test_feedback_outside_the_table_needs_explicit_m():
    with pytest.raises(ConfigError, match="queries_per_session"):
        resolve_config("walker-walk", overrides={"pebble.feedback": 300})
    config = resolve_config("walker-walk", overrides={"pebble.feedback": 300, "pebble.queries_per_session": 30})
    assert config.pebble.queries_per_session == 30


@pytest.mark.parametrize(
    "overrides,field",
    [
        ({"pebble.feedback": 10, "pebble.queries_per_session": 20}, "pebble.feedback"),
        ({"sac.actor_lr": -1e-3}, "actor_lr"),
        ({"reward.lr": 0.0}, "lr"),
        ({"steps": 0}, "steps"),
        ({"pebble.session_every": -5}, "session_every"),
    ],
)
def test_impossible_configs_name_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field):
        resolve_config("walker-walk", overrides=overrides)


def test_unknown_keys_and_names():
    with pytest.raises(ConfigError, match="sac.nope") as info:
        resolve_config("walker-walk", overrides={"sac.nope": 1})
    assert "actor_lr" in str(info.value)  # lists the valid keys
    with pytest.raises(UnknownNameError, match="walker-walk"):
        resolve_config("dmc/walker-wallk")
    with pytest.raises(ConfigError, match="sac, pebble|pebble"):
        resolve_config("walker-walk", algo="ppo2")
    with pytest.raises(UnknownNameError, match="demo"):
        resolve_config("walker-walk", profile="laptop")


def test_type_checks_and_roundtrip():
    with pytest.raises(ConfigError, match="steps expects an integer"):
        resolve_config("walker-walk", overrides={"steps": "many"})
    config = resolve_config("button-press", overrides={"sac.actor_lr": 1, "seed": 3})
    assert isinstance(config.sac.actor_lr, float)
    again = RunConfig.from_dict(json.loads(config.to_json()))
    assert again == config


def test_parse_override_values():
    assert parse_override("sac.actor_lr=1e-3") == ("sac.actor_lr", 1e-3)
    assert parse_override("steps=2000") == ("steps", 2000)
    assert parse_override("pebble.teacher=noisy") == ("pebble.teacher", "noisy")
    assert parse_override("pebble.teacher_overrides={beta: 2}") == ("pebble.teacher_overrides", {"beta": 2})
    with pytest.raises(ConfigError, match="key=value"):
        parse_override("sac.actor_lr")
