"""The PPO loop (``algo=ppo|prefppo``): its timeline, learning on the toy task, and resume.

The agent's own maths (GAE, the clipped loss, the value-head reset) is tested in
tests/agents/test_ppo.py; here the loop that composes it with vector envs and the shared
feedback session.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from reedrl.agents import PPOAgent
from reedrl.algorithms.prefppo import PrefPPOLoop, PrefPPOState
from reedrl.data.preferences import PreferenceDataset
from reedrl.runs.presets import feedback_schedule, resolve_config
from reedrl.runs.train import build_ppo_components, new_run, resolve_vector_env
from tests.conftest import kill_once_labelled, run_cli, start_cli

TOY = {"threads": 1, "eval_episodes": 2, "eval_every": 4000}


def recorded_toy_run(tmp_path, algo="prefppo", **overrides):
    config = resolve_config("toy/point-reach", algo=algo, overrides={**TOY, **overrides})
    parts = build_ppo_components(config, new_run(config, tmp_path), resume=False)
    state = PrefPPOState()
    events: list[tuple[str, int]] = []
    sessions, evaluations = [], []

    def emit(name, s, data):
        if name == "session":
            sessions.append(s.step)
        elif name == "eval":
            evaluations.append(float(np.mean(data["returns"])))

    loop = PrefPPOLoop(parts, state, emit)
    for name in ("_entropy_reward", "_score"):
        original = getattr(loop, name)

        def wrapped(*args, _original=original, _name=name, **kwargs):
            events.append((_name, state.step))
            return _original(*args, **kwargs)

        setattr(loop, name, wrapped)
    reset = parts.agent.reset_value_head

    def reset_value_head():
        events.append(("reset_value_head", state.step))
        reset()

    parts.agent.reset_value_head = reset_value_head
    loop.run()
    return config, parts, state, events, sessions, evaluations


def test_prefppo_timeline_entropy_then_r_hat_sessions_on_rollout_boundaries(tmp_path):
    config, parts, state, events, sessions, _ = recorded_toy_run(tmp_path, steps=8000, **{"pebble.feedback": 60, "pebble.queries_per_session": 20})
    rollout = config.prefppo.num_envs * config.ppo.n_steps
    first, every = feedback_schedule(config)
    assert (first, every) == (2000, 2000) and rollout == 400
    entropy = [step for name, step in events if name == "_entropy_reward"]
    scored = [step for name, step in events if name == "_score"]
    # every step of the phase on the entropy reward (one call per vector step), r_hat after
    assert entropy == list(range(0, first, config.prefppo.num_envs))
    assert min(scored) == first and max(entropy) < first
    # the first session right after the update of the rollout that reaches the phase's end,
    # then one every K rounded up to whole rollouts, while feedback remains
    assert sessions == list(range(first, 8000, every)) == [2000, 4000, 6000]
    assert [step for name, step in events if name == "reset_value_head"] == [first]
    assert state.feedback_used == 3 * config.pebble.queries_per_session
    # the transition store holds every step of every env, the unsupervised phase included
    assert len(parts.buffer) == 8000 and parts.buffer.num_episodes == 8000 // 50


def test_prefppo_with_the_oracle_beats_a_random_policy_on_the_toy_task(tmp_path):
    *_, evaluations = recorded_toy_run(tmp_path, seed=1)
    # a random policy scores about -60 (the first evaluations); the goal is 0
    assert evaluations[-1] > -25, evaluations


def test_ppo_on_the_ground_truth_learns_the_toy_task(tmp_path):
    *_, evaluations = recorded_toy_run(tmp_path, algo="ppo", seed=0, steps=12_000)
    assert evaluations[-1] > -12, evaluations


def test_relabel_rollout_rescores_the_rollout_after_a_session(tmp_path):
    *_, events, sessions, _ = recorded_toy_run(tmp_path, steps=4400, **{"prefppo.relabel_rollout": True, "pebble.feedback": 40,
                                                                 "pebble.queries_per_session": 20})
    # after the session at 4000 (collected rollout 3600-4000): one extra scoring of the rollout
    assert sessions == [2000, 4000]
    assert [step for name, step in events if name == "_score"].count(4000) == 2


PPO_ARGS = [
    "--algo", "prefppo", "--steps", "1200", "--no-progress", "--feedback", "20",
    "--set", "episode_length=50", "--set", "eval_every=600", "--set", "eval_episodes=1", "--set", "checkpoint_every=300",
    "--set", "prefppo.num_envs=6", "--set", "ppo.n_steps=50", "--set", "prefppo.unsup_steps=300",
    "--set", "pebble.session_every=300", "--set", "pebble.queries_per_session=10", "--set", "pebble.segment_length=10",
    "--set", "ppo.hidden_units=32", "--set", "ppo.batch_size=64", "--set", "ppo.n_epochs=2", "--set", "ppo.unsuper_n_epochs=2",
    "--set", "reward.max_epochs=2", "--set", "reward.hidden_units=32", "--set", "threads=1",
]


def eval_rows(run):
    with open(run / "eval.csv", newline="") as f:
        return [(r["step"], r["eval_return"], r["feedback_used"]) for r in csv.DictReader(f)]


def test_prefppo_on_walker_through_the_cli_resumes_after_sigkill_as_the_uninterrupted_run(tmp_path):
    """PrefPPO + contrastive REED + RUNE: the agent, the observation statistics, the store and
    REED's heads all come back from the checkpoint."""
    out = tmp_path / "runs"
    args = [*PPO_ARGS, "--aux", "reed-contrastive", "--bonus", "rune", "--set", "reed.epochs=1", "--set", "reed.batch_size=64"]
    reference = run_cli("train", "walker-walk", *args, "--out", str(out), "--name", "ref", timeout=600)
    assert reference.returncode == 0, reference.stderr[-2000:]
    with open(out / "ref" / "sessions.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [300, 600]  # logs sessions like PEBBLE
    assert all(np.isfinite(float(r["reed/holdout_top1"])) for r in rows)

    victim = out / "victim"
    process = start_cli("train", "walker-walk", *args, "--out", str(out), "--name", "victim")
    kill_once_labelled(process, victim, queries=20)  # without warning, once the second session's labels are on disk
    assert not (victim / "summary.json").exists()
    checkpoint = victim / "checkpoints" / (victim / "checkpoints" / "LATEST").read_text().strip()
    assert torch.load(checkpoint / "state.pt", weights_only=False)["loop"]["feedback_used"] < 20  # labels to reuse

    resumed = run_cli("train", "--resume", str(victim), "--no-progress", timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    got, ref = (json.loads((r / "summary.json").read_text()) for r in (victim, out / "ref"))
    for key in ("steps", "episodes", "feedback_used", "feedback_labelled", "final_eval_return", "reward_accuracy"):
        assert got[key] == ref[key], key
    assert eval_rows(victim) == eval_rows(out / "ref")
    ref_log, got_log = (PreferenceDataset.open(run / "preferences.log") for run in (out / "ref", victim))
    assert got_log.num_queries == ref_log.num_queries == 20  # no label asked twice
    for a, b in zip(got_log.training_arrays(), ref_log.training_arrays(), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("args,needle", [
    (["--set", "ppo.clip_range=-1"], "ppo.clip_range"),
    (["--set", "ppo.n_steps=0"], "ppo.n_steps"),
    (["--set", "prefppo.num_envs=3"], "prefppo.num_envs"),
    (["--set", "prefppo.vector_env=threads"], "sync, async"),
    (["--reward-obs", "pixels"], "PEBBLE's only"),
])
def test_bad_ppo_config_values_name_their_field(tmp_path, args, needle):
    result = run_cli("train", "walker-walk", "--algo", "prefppo", *args, "--out", str(tmp_path / "runs"), timeout=60)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("reedrl: error:") and needle in lines[0], result.stderr
    assert not (tmp_path / "runs").exists()


def test_report_normalises_prefppo_by_ppo_on_the_same_task(tmp_path):
    out = tmp_path / "runs"
    common = ["--steps", "4000", "--no-progress", "--out", str(out), "--set", "threads=1", "--set", "eval_episodes=1"]
    for args in (["--algo", "ppo"], ["--algo", "prefppo", "--feedback", "20", "--set", "pebble.queries_per_session=20"]):
        result = run_cli("train", "toy/point-reach", *args, *common, timeout=300)
        assert result.returncode == 0, result.stderr[-2000:]
    report = run_cli("report", str(out), "--out", str(tmp_path / "report"), timeout=300)
    assert report.returncode == 0, report.stderr[-2000:]
    table = (tmp_path / "report" / "normalized_returns_prefppo.md").read_text()
    assert "PrefPPO" in table and "point-reach" in table
    assert "no ground-truth PPO runs" not in report.stdout


def test_sharded_vector_env_runs_the_same_prefppo_as_sync(tmp_path):
    # The env workers change where envs are stepped, never what they return: the same sessions
    # and evaluations, to the bit.
    overrides = {"steps": 4400, "pebble.feedback": 40, "pebble.queries_per_session": 20}
    *_, sessions_sync, evals_sync = recorded_toy_run(tmp_path / "sync", **overrides)
    *_, sessions_sharded, evals_sharded = recorded_toy_run(tmp_path / "sharded", **overrides, **{"prefppo.vector_env": "sharded"})
    assert sessions_sharded == sessions_sync and len(sessions_sync) == 2
    assert evals_sharded == evals_sync and len(evals_sync) >= 2


@pytest.mark.parametrize("task,overrides,expected", [
    ("walker-walk", {"threads": 2}, "sharded"),
    ("metaworld/button-press-v3", {"threads": 4}, "sharded"),
    ("walker-walk", {"threads": 1}, "sync"),  # a sweep's one-core run keeps to its core
    ("walker-walk", {"threads": 2, "human.record": True}, "sync"),  # clips read states in-process
    ("toy/point-reach", {"threads": 2}, "sync"),  # too cheap for a process hop per step
    ("walker-walk", {"threads": 2, "prefppo.vector_env": "async"}, "async"),  # explicit choices stay
    ("walker-walk", {"threads": 1, "prefppo.vector_env": "sharded"}, "sharded"),
])
def test_auto_vector_env_picks_sharded_only_where_it_pays(task, overrides, expected):
    config = resolve_config(task, algo="prefppo", aux="none", overrides=overrides)
    assert config.prefppo.vector_env == overrides.get("prefppo.vector_env", "auto")
    assert resolve_vector_env(config) == expected


def test_rollouts_act_on_one_torch_thread_and_restore_the_run_s_count(tmp_path, monkeypatch):
    # After each op, idle torch threads spin on the core the env workers need: acting (a
    # (num_envs, obs) forward) runs on one thread; the update gets the run's threads back.
    seen: dict[str, set[int]] = {"act": set(), "update": set()}
    act, update = PPOAgent.act, PPOAgent.update

    def spy_act(self, *args, **kwargs):
        seen["act"].add(torch.get_num_threads())
        return act(self, *args, **kwargs)

    def spy_update(self, *args, **kwargs):
        seen["update"].add(torch.get_num_threads())
        return update(self, *args, **kwargs)

    monkeypatch.setattr(PPOAgent, "act", spy_act)
    monkeypatch.setattr(PPOAgent, "update", spy_update)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        recorded_toy_run(tmp_path, **{"steps": 4400, "pebble.feedback": 40, "pebble.queries_per_session": 20, "threads": 2})
    finally:
        after = torch.get_num_threads()
        torch.set_num_threads(before)
    assert seen["update"] == {2} and 1 in seen["act"]
    # the unsupervised phase (its k-NN reward is a large product per step) and evaluation act
    # with the run's threads
    assert seen["act"] == {1, 2} and after == 2


def test_auto_vector_env_stays_sync_where_there_is_no_forkserver(monkeypatch):
    import multiprocessing

    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])  # as on Windows
    config = resolve_config("walker-walk", algo="prefppo", aux="none", overrides={"threads": 2})
    assert resolve_vector_env(config) == "sync"
