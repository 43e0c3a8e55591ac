"""``--profile mlreed``: the REED authors' public code's own values (issue 28, item 2).

apple/ml-reed (aa72b74) composes ``reed/experiment_configs/train_REED.yaml`` with the task
file's ``pebble`` section and its ``contrastive_reed`` / ``distillation_reed`` section
(``reed/experiments/run_preference_experiment.py``). Where those set a REED or reward-model
value that differs from what the paper profile resolves, the profile sets ml-reed's; every
other value is the paper profile's. ``EXPECTED`` is that table (ml-reed file and key beside
each value in ``reedrl.runs.presets.MLREED_REED_PRESETS``).
"""

from __future__ import annotations

import json
import warnings

import pytest

from reedrl.errors import ConfigError
from reedrl.runs.presets import TASK_PRESETS, resolve_config
from tests.conftest import run_cli

_METAWORLD_CONTRASTIVE = {"reed.temperature": 0.1, "reed.comparison_units": 256, "reward.state_embed_size": 10,
                          "reed.every_n_updates": 4}
_METAWORLD_DISTILLATION = {"reed.comparison_units": 256, "reed.lr": 5e-5, "reed.epochs": 20, "reed.batch_size": 256,
                           "reward.state_embed_size": 39, "reed.every_n_updates": 4}
EXPECTED: dict[tuple[str, str], dict[str, object]] = {
    ("dmc/walker-walk", "reed-contrastive"): {"reed.temperature": 0.5, "reed.comparison_units": 256},
    ("dmc/cheetah-run", "reed-contrastive"): {"reed.temperature": 0.5, "reed.comparison_units": 256},
    ("dmc/quadruped-walk", "reed-contrastive"): {"reed.temperature": 0.5, "reed.comparison_units": 256},
    **{(task, "reed-contrastive"): _METAWORLD_CONTRASTIVE for task in (
        "metaworld/button-press-v3", "metaworld/drawer-open-v3", "metaworld/drawer-close-v3",
        "metaworld/window-open-v3", "metaworld/door-open-v3")},
    ("metaworld/sweep-into-v3", "reed-contrastive"): {
        "reed.temperature": 0.1, "reward.state_embed_size": 10, "reed.every_n_updates": 4, "reed.k": 10,
        "reed.comparison_units": 32},
    ("dmc/walker-walk", "reed-distillation"): {"reed.comparison_units": 256},
    ("dmc/cheetah-run", "reed-distillation"): {"reed.comparison_units": 256},
    ("dmc/quadruped-walk", "reed-distillation"): {"reed.comparison_units": 256},
    **{(task, "reed-distillation"): _METAWORLD_DISTILLATION for task in (
        "metaworld/button-press-v3", "metaworld/drawer-open-v3", "metaworld/drawer-close-v3",
        "metaworld/window-open-v3", "metaworld/door-open-v3")},
    ("metaworld/sweep-into-v3", "reed-distillation"): {
        "reed.comparison_units": 256, "reed.lr": 1e-4, "reed.epochs": 20, "reed.batch_size": 128,
        "reward.state_embed_size": 78, "reward.action_embed_size": 12, "reed.every_n_updates": 1},
}


def _flat(node: dict, prefix: str = "") -> dict[str, object]:
    flat: dict[str, object] = {}
    for key, value in node.items():
        if isinstance(value, dict) and key not in ("env_kwargs", "teacher_overrides"):
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _resolved(task: str, profile: str, aux: str, algo: str = "pebble") -> dict[str, object]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the paper's MetaWorld budget note
        return _flat(resolve_config(task, algo=algo, profile=profile, aux=aux).to_dict())


def test_the_expected_table_covers_every_preset_task_and_both_objectives():
    assert set(EXPECTED) == {(task, aux) for task in TASK_PRESETS for aux in ("reed-contrastive", "reed-distillation")}


def test_walker_contrastive_takes_ml_reeds_temperature_and_comparison_width():
    config = resolve_config("walker-walk", aux="reed-contrastive", profile="mlreed")
    assert config.reed.temperature == 0.5  # ml-reed tasks/walker_walk.yaml contrastive_reed.temperature
    assert config.reed.comparison_units == 256  # ml-reed train_REED.yaml self_future_consistency_comparison_hidden_size
    paper = resolve_config("walker-walk", aux="reed-contrastive")
    assert (paper.reed.temperature, paper.reed.comparison_units) == (0.005, 5)


def test_metaworld_contrastive_takes_temperature_0_1():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        config = resolve_config("button-press", aux="reed-contrastive", profile="mlreed")
    assert config.reed.temperature == 0.1  # ml-reed tasks/button_press.yaml contrastive_reed.temperature
    assert config.reward.state_embed_size == 10 and config.reed.every_n_updates == 4


@pytest.mark.parametrize("task,aux", sorted(EXPECTED))
def test_everything_else_is_the_paper_profiles_resolution(task, aux):
    paper, mlreed = _resolved(task, "paper", aux), _resolved(task, "mlreed", aux)
    differing = {key: mlreed[key] for key in paper if mlreed[key] != paper[key]}
    assert differing == EXPECTED[(task, aux)]


@pytest.mark.parametrize("algo,aux", [("pebble", "none"), ("sac", "none"), ("ppo", "none"), ("prefppo", "none")])
def test_runs_without_reed_are_the_paper_profiles(algo, aux):
    for task in ("walker-walk", "sweep-into"):
        assert _resolved(task, "mlreed", aux, algo) == _resolved(task, "paper", aux, algo)


def test_prefppo_with_reed_takes_the_same_reed_values():
    config = resolve_config("walker-walk", algo="prefppo", aux="reed-contrastive", profile="mlreed")
    assert (config.reed.temperature, config.reed.comparison_units) == (0.5, 256)


def test_overrides_still_win_over_the_profile():
    config = resolve_config("walker-walk", aux="reed-contrastive", profile="mlreed",
                            overrides={"reed.temperature": 0.005})
    assert (config.reed.temperature, config.reed.comparison_units) == (0.005, 256)


def test_what_ml_reed_has_no_values_for_is_refused():
    with pytest.raises(ConfigError, match="state observations"):
        resolve_config("walker-walk", aux="reed-contrastive", profile="mlreed", reward_obs="pixels")
    with pytest.raises(ConfigError, match="walker_walk"):  # no ml-reed task config: names those it has
        resolve_config("dmc/cartpole-swingup", aux="reed-contrastive", profile="mlreed")
    # without REED the profile sets nothing, so any task runs
    assert resolve_config("dmc/cartpole-swingup", profile="mlreed") == resolve_config("dmc/cartpole-swingup")


def test_print_config_through_the_cli_shows_ml_reeds_walker_values():
    done = run_cli("train", "walker-walk", "--aux", "reed-contrastive", "--profile", "mlreed", "--print-config")
    assert done.returncode == 0, done.stderr
    config = json.loads(done.stdout)
    assert (config["reed"]["temperature"], config["reed"]["comparison_units"]) == (0.5, 256)
    assert config["reed"]["epochs"] == 20 and config["reed"]["optimizer"] == "sgd"  # the paper's walker row, unchanged
    bad = run_cli("train", "walker-walk", "--profile", "ml-reed", "--print-config")
    assert bad.returncode == 2 and "mlreed" in bad.stderr and "valid choices" in bad.stderr


def test_the_comparison_protocol_runs_contrastive_reed_at_the_mlreed_profile():
    from pathlib import Path

    from reedrl.sweeps.spec import SweepSpec, expand

    root = Path(__file__).resolve().parents[2] / "benchmarks" / "protocols"
    spec = SweepSpec.load(root / "cpu-mini-spr-mlreed.yaml")
    runs = expand(spec, out="/nonexistent/mlreed")
    assert spec.profile == "mlreed" and len(runs) == 10
    assert {run.config.aux for run in runs} == {"reed-contrastive"}
    assert sorted(run.config.seed for run in runs) == list(range(10))
    assert {(run.config.reed.temperature, run.config.reed.comparison_units) for run in runs} == {(0.5, 256)}
    # the same runs as cpu-mini-spr's reed-contrastive but for the profile's two values and the label
    paper = {run.config.seed: run.config for run in expand(SweepSpec.load(root / "cpu-mini-spr.yaml"), out="/x")
             if run.method == "reed-contrastive"}
    for run in runs:
        ours, theirs = _flat(run.config.to_dict()), _flat(paper[run.config.seed].to_dict())
        assert {k for k in ours if ours[k] != theirs[k]} == {"reed.temperature", "reed.comparison_units", "label"}
    # no run name (nor method label) of cpu-mini-spr: reported side by side, they stay apart
    names = {run.name for run in expand(SweepSpec.load(root / "cpu-mini-spr.yaml"), out="/x")}
    assert not names & {run.name for run in runs}
    assert {run.method for run in runs}.isdisjoint(SweepSpec.load(root / "cpu-mini-spr.yaml").methods)
