"""Third-party methods through the ``reedrl.plugins`` entry point group (issue 27, item 2): a
package outside src/ registers a query sampler and a reward trainer; `reedrl train`, a sweep
and a report use and name them. Nothing in src/ knows the plugin."""

import csv
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml

from reedrl import registry
from reedrl.errors import ConfigError
from tests.conftest import TINY, cli_env, run_cli, run_cli_dying_after_checkpoint

PLUGIN = '''
"""A reedrl plugin: a sampler that takes the first candidates, a trainer that counts pairs."""

import numpy as np

import reedrl
from reedrl.algorithms.hooks import LoopHook
from reedrl.rewards.trainer import PreferenceRewardTrainer


class FirstPairs:
    """Picks the first ``num_queries`` candidate pairs (a deterministic toy sampler)."""

    def __init__(self, candidate_multiplier=10):
        self.candidate_multiplier = int(candidate_multiplier)

    def select(self, candidates, num_queries, rng, scorer, labelled):
        return np.arange(num_queries, dtype=np.int64)


class CountingBT(PreferenceRewardTrainer):
    """Bradley-Terry training that also reports how many pairs it has trained on, in total."""

    def __init__(self, ensemble, config, rng):
        super().__init__(ensemble, config, rng=rng)
        self.total_pairs = 0

    def train(self, obs_1, act_1, obs_2, act_2, labels, batch_size=None):
        metrics = super().train(obs_1, act_1, obs_2, act_2, labels, batch_size)
        self.total_pairs += len(labels)
        return {**metrics, "demo/total_pairs": float(self.total_pairs)}


class FirstWins:
    """A teacher that always prefers the first segment."""

    name, costly, asks_person = "first-wins", False, False

    def __init__(self, segment_length, episode_length, seed, **overrides):
        self.references = []

    def label(self, rewards_1, rewards_2):
        return np.ones(len(rewards_1))

    def update_reference(self, mean_episode_return):
        self.references.append(mean_episode_return)

    def state_dict(self):
        return {"references": list(self.references)}

    def load_state_dict(self, state):
        self.references = list(state["references"])


class SessionCounter(LoopHook):
    """An auxiliary task that only counts the sessions it was run in."""

    def __init__(self, reward_model, generator, config):
        self.sessions = 0

    def before_reward_update(self, context):
        self.sessions += 1
        return {"counter/sessions": float(self.sessions)}

    def state_dict(self):
        return {"sessions": self.sessions}

    def load_state_dict(self, state):
        self.sessions = state["sessions"]


class ConstantBonus:
    """A bonus of 1 on every transition, weighted 0.25."""

    metric_prefix = "constant"

    def __init__(self, config):
        pass

    def score(self, reward_model, obs, actions):
        rewards = reward_model.predict(obs, actions)
        return rewards, np.ones_like(rewards)

    def weight(self, step):
        return 0.25


def register():
    reedrl.register("teacher", "first-wins", FirstWins, description="always the first segment (a plugin's)")
    reedrl.register("aux", "session-counter", SessionCounter, description="counts sessions (a plugin's)")
    reedrl.register("bonus", "constant", ConstantBonus, description="a constant bonus (a plugin's)")
    reedrl.register("sampler", "first-pairs", lambda candidate_multiplier=10: FirstPairs(candidate_multiplier),
                    description="the first candidates (a plugin's)", citation="tests/test_plugins.py")
    reedrl.register("reward_trainer", "counting-bt", lambda ensemble, config, rng, **_: CountingBT(ensemble, config, rng),
                    description="Bradley-Terry that counts its pairs (a plugin's)", report_name="CountingBT")
'''


@pytest.fixture
def plugin_path(tmp_path, monkeypatch):
    """The plugin installed as a wheel would leave it: a module and a dist-info with its entry point."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "reedrl_demo_plugin.py").write_text(PLUGIN)
    info = site / "reedrl_demo_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: reedrl-demo-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[reedrl.plugins]\ndemo = reedrl_demo_plugin:register\n")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(site), cli_env()["PYTHONPATH"]]))
    return site


def plugin_env():
    return {**cli_env(), "PYTHONPATH": os.environ["PYTHONPATH"]}


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_plugins_sampler_and_reward_trainer_train_sweep_and_report(plugin_path, tmp_path):
    assert "first-pairs" not in registry.names("sampler")  # this process never saw the plugin
    # `reedrl --help` lists them, from the registry
    helped = run_cli("train", "--help")
    assert "first-pairs:" in " ".join(helped.stdout.split())
    done = run_cli("train", "point-reach", "--sampler", "first-pairs", "--reward-trainer", "counting-bt", "--steps", "1000",
                   "--out", str(tmp_path), "--name", "run", "--no-progress", *TINY)
    assert done.returncode == 0, done.stderr
    config = json.loads((tmp_path / "run" / "config.json").read_text())["config"]
    assert config["pebble"]["sampler"] == "first-pairs" and config["reward_trainer"] == "counting-bt"
    sessions = read_csv(tmp_path / "run" / "sessions.csv")
    # its train() ran at each session, on every label so far (10, 20, 30 pairs)
    assert [float(row["demo/total_pairs"]) for row in sessions] == [10.0, 30.0, 60.0]

    # a sweep whose method uses them, and a report that names them
    base = {key: yaml.safe_load(value) for key, _, value in (text.partition("=") for text in TINY[1::2])}
    del base["threads"]
    spec = {"name": "plugged", "out": str(tmp_path / "sweep"), "base": {**base, "steps": 1000},
            "methods": {"plugged": {"algo": "pebble", "overrides": {"pebble.sampler": "first-pairs",
                                                                   "reward_trainer": "counting-bt"}},
                        "sac": {"algo": "sac"}},
            "grid": {"task": ["toy/point-reach"], "method": ["plugged", "sac"], "seed": [0]}}
    path = tmp_path / "plugged.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    swept = run_cli("sweep", str(path), "--workers", "1", timeout=600)
    assert swept.returncode == 0, swept.stdout[-2000:] + swept.stderr[-2000:]
    assert (tmp_path / "sweep" / "point-reach" / "plugged-s0" / "summary.json").is_file()
    reported = run_cli("report", str(tmp_path / "sweep"), "--method-names", "derived")
    assert reported.returncode == 0, reported.stderr
    report_dir = tmp_path / "sweep" / "report"
    text = "".join(p.read_text() for p in report_dir.glob("*.md"))
    assert "CountingBT" in text  # the derived name of a PEBBLE run with the plugin's trainer


def test_a_plugins_teacher_auxiliary_task_and_bonus_train(plugin_path, tmp_path):
    # killed after the checkpoint at 600 (one session held), then resumed: the hook's and the
    # teacher's states come back from the checkpoint
    killed = run_cli_dying_after_checkpoint(600, "train", "point-reach", "--teacher", "first-wins", "--aux", "session-counter",
                                            "--bonus", "constant", "--steps", "1000", "--out", str(tmp_path), "--name", "run",
                                            "--no-progress", *TINY)
    assert killed.returncode == -9, killed.stderr
    done = run_cli("train", "--resume", str(tmp_path / "run"), "--no-progress")
    assert done.returncode == 0, done.stderr
    sessions = read_csv(tmp_path / "run" / "sessions.csv")
    assert [float(row["counter/sessions"]) for row in sessions] == [1.0, 2.0, 3.0]  # the hook ran in each session
    assert [float(row["constant/beta"]) for row in sessions] == [0.25] * 3  # the bonus relabelled the buffer
    assert [float(row["constant/bonus_mean"]) for row in sessions] == [1.0] * 3
    from reedrl.data.preferences import PreferenceDataset

    log = PreferenceDataset.open(tmp_path / "run" / "preferences.log")
    labels = np.concatenate([log.session_labels(i) for i in log.session_ids])
    assert len(labels) == 30 and (labels == 1.0).all()  # every label the plugin teacher's


def test_register_refuses_a_name_taken_and_a_bad_kind():
    with pytest.raises(ConfigError, match="sampler 'uniform' is already registered \\(by reedrl\\)"):
        registry.register("sampler", "uniform", description="x")
    with pytest.raises(ConfigError, match="unknown kind 'optimiser'"):
        registry.register("optimiser", "adam", description="x")


def test_a_broken_plugin_is_a_warning_and_its_names_stay_unknown(tmp_path):
    site = tmp_path / "site"
    info = site / "broken-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[reedrl.plugins]\nbroken = no_such_module_anywhere:register\n")
    env = {**cli_env(), "PYTHONPATH": os.pathsep.join([str(site), cli_env()["PYTHONPATH"]])}
    done = subprocess.run([sys.executable, "-m", "reedrl", "train", "point-reach", "--sampler", "nope", "--print-config"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 2
    assert "reedrl plugin broken (no_such_module_anywhere:register) failed to load: ModuleNotFoundError" in done.stderr
    assert "unknown sampler 'nope'; valid choices:" in done.stderr.splitlines()[-1]


def test_the_registry_and_the_component_tables_agree():
    from reedrl.rewards import REWARD_NETWORKS
    from reedrl.teachers import TEACHER_PRESETS

    assert set(registry.names("reward_network")) == set(REWARD_NETWORKS)
    assert set(registry.names("teacher")) == {*TEACHER_PRESETS, "human"}
    for kind in ("sampler", "reward_trainer", "teacher"):
        for method in registry.methods(kind).values():
            assert method.description and (method.build is not None or method.name == "human"), (kind, method.name)
    for kind in ("aux", "bonus"):  # every one but "none" is built through its registry entry
        for method in registry.methods(kind).values():
            assert (method.build is None) == (method.name == "none"), (kind, method.name)


def test_a_registered_task_trains_with_the_generic_preset(tmp_path):
    code = textwrap.dedent('''
        import gymnasium as gym, reedrl
        reedrl.register("task", "mylab/pendulum", lambda **kw: gym.make("Pendulum-v1", **kw),
                        description="Pendulum under a lab's own name")
        config = reedrl.configure("mylab/pendulum", profile="demo")
        assert config.task == "mylab/pendulum" and config.episode_length == 200 and config.sac.hidden_units == 256
        assert "mylab/pendulum" in reedrl.envs.list_tasks()
        env = reedrl.make_env("mylab/pendulum", seed=0)
        assert env.suite == "mylab" and env.observation_space.shape == (3,)
        print("OK")
    ''')
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=cli_env(), timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "OK", done.stderr[-2000:]
    with pytest.raises(ConfigError, match="a task is named SUITE/NAME"):
        registry.register("task", "pendulum", lambda: None, description="x")
