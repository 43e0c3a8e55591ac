import json
import warnings

import pytest

from reedrl.algorithms.config import PebbleConfig
from reedrl.errors import BudgetWarning, ConfigError, UnknownNameError
from reedrl.runs.config import RunConfig, parse_override
from reedrl.runs.presets import (
    QUERIES_PER_SESSION,
    TASK_PRESETS,
    resolve_config,
    spendable_feedback,
)


def test_presets_follow_the_paper_tables():
    walker = resolve_config("walker-walk")
    assert walker.task == "dmc/walker-walk"
    assert (walker.sac.hidden_units, walker.sac.hidden_layers, walker.sac.batch_size) == (1024, 2, 512)
    assert walker.sac.actor_lr == 5e-4 and walker.steps == 500_000
    assert (walker.pebble.feedback, walker.pebble.queries_per_session, walker.pebble.session_every) == (500, 50, 20_000)
    assert resolve_config("cheetah-run").sac.critic_lr == 1e-3
    quadruped = resolve_config("dmc/quadruped-walk")
    assert (quadruped.sac.actor_lr, quadruped.steps, quadruped.pebble.session_every) == (1e-4, 1_000_000, 30_000)
    with pytest.warns(BudgetWarning):  # next test
        button = resolve_config("button-press")
    assert button.task == "metaworld/button-press-v3"
    assert (button.sac.hidden_units, button.sac.hidden_layers, button.sac.batch_size) == (256, 3, 1024)
    assert (button.pebble.segment_length, button.pebble.session_every, button.pebble.feedback_requested) == (25, 5000, 10_000)
    with pytest.warns(BudgetWarning):
        assert resolve_config("metaworld/sweep-into-v3").steps == 1_000_000
    assert len(TASK_PRESETS) == 9


@pytest.mark.parametrize("suite,task", [("dmc", "walker-walk"), ("metaworld", "door-open")])
def test_feedback_amount_selects_queries_per_session(suite, task):
    for budget, m in QUERIES_PER_SESSION[suite].items():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BudgetWarning)  # MetaWorld: next test
            config = resolve_config(task, overrides={"pebble.feedback": budget})
        assert config.pebble.queries_per_session == m
        # the paper sets M so that feedback always ends at the same episode
        assert config.pebble.feedback_requested in (None, budget)


# Paper T3/T4 MetaWorld: 500k steps (1M sweep-into), K = 5k, first session at 1000 + 9000.
SPENDABLE = {
    ("button-press", 10_000): 4900, ("button-press", 20_000): 9800, ("window-open", 5000): 2450,
    ("door-open", 2500): 1176, ("sweep-into", 10_000): 9900, ("sweep-into", 2500): 2376,
}


@pytest.mark.parametrize("task,budget", sorted(SPENDABLE))
def test_a_paper_budget_its_schedule_cannot_spend_warns_and_resolves_to_what_it_can(task, budget):
    with pytest.warns(BudgetWarning, match=f"pebble.feedback={SPENDABLE[task, budget]} "):
        config = resolve_config(task, overrides={"pebble.feedback": budget})
    assert (config.pebble.feedback, config.pebble.feedback_requested) == (SPENDABLE[task, budget], budget)
    assert spendable_feedback(config) == config.pebble.feedback
    assert json.loads(config.to_json())["pebble"]["feedback_requested"] == budget  # written to config.json


def test_dmc_paper_budgets_are_spendable_and_warn_nothing():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for task in ("walker-walk", "cheetah-run", "quadruped-walk"):
            for budget in QUERIES_PER_SESSION["dmc"]:
                config = resolve_config(task, overrides={"pebble.feedback": budget})
                assert config.pebble.feedback_requested is None
                assert spendable_feedback(config) == budget


@pytest.mark.parametrize("overrides,fields", [
    ({"steps": 20_000}, "steps"),  # DMC: one session of 50 fits
    ({"pebble.session_every": 100_000}, "pebble.session_every"),
    ({"pebble.feedback": 300, "pebble.queries_per_session": 5}, "pebble.queries_per_session"),
])
def test_an_explicit_schedule_that_cannot_spend_the_budget_is_an_error_naming_the_fields(overrides, fields):
    with pytest.raises(ConfigError, match=f"cannot be spent.*{fields}"):
        resolve_config("walker-walk", overrides=overrides)


def test_spendable_feedback_counts_sessions_below_the_last_step():
    def spendable(steps: int) -> int:
        pebble = PebbleConfig(num_seed_steps=10, num_unsup_steps=90, feedback=100, queries_per_session=10, session_every=50)
        return spendable_feedback(RunConfig(task="toy/point-reach", steps=steps, pebble=pebble))

    assert spendable(100) == 0  # the first session would be at step 100
    assert spendable(101) == 10
    assert spendable(151) == 20 and spendable(150) == 10
    assert spendable(10_000) == 100  # capped by the budget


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


def test_pixel_presets_follow_the_image_rows_of_the_paper_tables():
    walker = resolve_config("walker-walk", aux="reed-contrastive", reward_obs="pixels")
    assert (walker.reward.obs, walker.reward.network, walker.reward.normalize_frames) == ("pixels", "saf", False)
    # Paper T5 image walker: Adam 1e-4, 5 epochs, batch 256, k 1; T6: comparison units 128, embeds as for states
    reed = walker.reed
    assert (reed.optimizer, reed.lr, reed.epochs, reed.batch_size, reed.k, reed.comparison_units) == ("adam", 1e-4, 5, 256, 1, 128)
    assert (walker.reward.state_embed_size, walker.reward.action_embed_size) == (20, 10)
    button = resolve_config("button-press", aux="reed-distillation", overrides={"reward.obs": "pixels"})
    assert (button.reed.k, button.reed.batch_size, button.reward.state_embed_size) == (5, 256, 30)  # T5 image button press
    sweep = resolve_config("sweep-into", aux="reed-contrastive", reward_obs="pixels")
    assert (sweep.reed.batch_size, sweep.reed.k, sweep.reed.every_n_updates) == (512, 5, 5)
    # PEBBLE on pixels is the SAF net with the conv encoder; state runs keep the state rows
    assert resolve_config("walker-walk", reward_obs="pixels").reward.network == "saf"
    state = resolve_config("walker-walk", aux="reed-contrastive")
    assert (state.reward.obs, state.reed.optimizer, state.reed.batch_size, state.reed.comparison_units) == ("state", "sgd", 12, 5)


def test_image_aug_preset_is_the_papers_table_and_needs_pixels():
    config = resolve_config("walker-walk", aux="image-aug-distillation", reward_obs="pixels")
    assert (config.aux_task, config.aux_objective) == ("image-aug", "distillation")
    assert (config.reward.lr, config.reward.normalize_frames) == (1e-4, True)  # reward model: lr 1e-4, normalised
    assert (config.reed.lr, config.reed.batch_size, config.reed.augmentation) == (5e-5, 256, "weak")  # SSL model
    assert (config.reed.optimizer, config.reed.epochs) == ("adam", 5)  # the image REED rows otherwise
    assert resolve_config("walker-walk", aux="reed-contrastive").aux_task == "spr"
    assert resolve_config("walker-walk").aux_task is None
    with pytest.raises(ConfigError, match="reward-obs pixels"):
        resolve_config("walker-walk", aux="image-aug-contrastive")
    with pytest.raises(ConfigError, match="valid choices: state, pixels"):
        resolve_config("walker-walk", reward_obs="rgb")
    with pytest.raises(ConfigError, match="image-aug-distillation"):
        resolve_config("walker-walk", aux="image-aug")  # the unknown-aux error lists every choice
    # ground-truth SAC has no reward model to render for
    assert not resolve_config("walker-walk", algo="sac", reward_obs="pixels").renders_frames
    assert resolve_config("walker-walk", reward_obs="pixels").renders_frames


def test_surf_and_mrn_presets_apply_only_to_runs_that_read_them():
    # A run that trains with plain BT keeps the SURF/MRN fields' defaults, so configs written
    # before SURF and MRN existed still match their protocol (a sweep skips or resumes them).
    from reedrl.algorithms.mrn import MRNConfig
    from reedrl.rewards.surf import SURFConfig

    plain = resolve_config("walker-walk", algo="pebble")
    assert plain.surf == SURFConfig() and plain.mrn == MRNConfig()
    surf = resolve_config("walker-walk", algo="pebble", overrides={"reward_trainer": "surf"})
    mrn = resolve_config("walker-walk", algo="pebble", overrides={"reward_trainer": "mrn"})
    assert surf.surf.reward_update == 1000 and surf.mrn == MRNConfig()
    assert mrn.mrn.num_meta_steps == 1000 and mrn.surf == SURFConfig()


# BASELINES.md sections 1 and 2, task by task: (task, SURF tau, SURF reward_update, MRN num_meta_steps).
# SURF tau: 0.99, 0.999 for Cheetah, Sweep Into, Window Open (section 1 table, row "tau").
# SURF reward_update: the [SURF] README runs, 1000 DMC (walker) / 20 MetaWorld (hammer) (row "reward_update").
# MRN num_meta_steps (section 2, paragraph "num_meta_steps"): 1000 walker; 3000 quadruped; 5000 cheetah,
# hammer, button press, drawer open, window open; 10000 door open, sweep into. Drawer close is not
# named there, so it keeps MRN's config default of 5000.
_BASELINE_ROWS = [
    ("dmc/walker-walk", 0.99, 1000, 1000),
    ("dmc/cheetah-run", 0.999, 1000, 5000),
    ("dmc/quadruped-walk", 0.99, 1000, 3000),
    ("metaworld/hammer-v3", 0.99, 20, 5000),
    ("metaworld/button-press-v3", 0.99, 20, 5000),
    ("metaworld/sweep-into-v3", 0.999, 20, 10_000),
    ("metaworld/drawer-open-v3", 0.99, 20, 5000),
    ("metaworld/drawer-close-v3", 0.99, 20, 5000),
    ("metaworld/window-open-v3", 0.999, 20, 5000),
    ("metaworld/door-open-v3", 0.99, 20, 10_000),
]


@pytest.mark.parametrize("task,tau,reward_update,num_meta_steps", _BASELINE_ROWS)
def test_surf_and_mrn_presets_follow_baselines_md_per_task(task, tau, reward_update, num_meta_steps):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BudgetWarning)  # MetaWorld's paper budget: test_presets_follow_the_paper_tables
        surf = resolve_config(task, algo="pebble", profile="paper", overrides={"reward_trainer": "surf"})
        mrn = resolve_config(task, algo="pebble", profile="paper", overrides={"reward_trainer": "mrn"})
    assert (surf.task, mrn.task) == (task, task)
    assert (surf.surf.tau, surf.surf.reward_update) == (tau, reward_update)
    assert mrn.mrn.num_meta_steps == num_meta_steps
    # The rest of section 1's "Defaults for reedrl" and section 2's outer loss, the same on every task.
    assert (surf.surf.mu, surf.surf.lambda_u, surf.surf.window, surf.surf.crop_range) == (4, 1.0, 5, 5)
    assert (surf.surf.inv_label_ratio, surf.surf.labelled_batch) == (10, 128)
    assert (mrn.mrn.outer_weight, mrn.mrn.outer_pairs) == (0.1, None)  # outer_weight 0.1; pairs = the last M


def test_baselines_md_rows_cover_the_papers_tasks():
    # every task with a paper preset has a row above (hammer: BASELINES.md's SURF/MRN runs only)
    assert set(TASK_PRESETS) <= {row[0] for row in _BASELINE_ROWS}
