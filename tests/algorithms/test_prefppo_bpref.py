"""``--profile bpref --algo prefppo`` is B-Pref's train_PrefPPO.py (issue 28, item 3): each of
its differences from ours is an option, and the profile sets them all."""

from __future__ import annotations

import numpy as np
import pytest

from reedrl.algorithms.loop import LoopState
from reedrl.data.replay import ReplayBuffer
from reedrl.runs.presets import resolve_config
from tests.algorithms.test_preference import make_learner


def test_the_bpref_profile_resolves_every_value_of_bpref_prefppo():
    walker = resolve_config("walker-walk", algo="prefppo", profile="bpref")
    assert walker.pebble.recent_episodes == 0  # every stored episode is a candidate (add_data_batch)
    assert walker.pebble.reference_episodes == 100  # the teacher's margin: SB3's last 100 episodes
    assert walker.prefppo.sessions_at_episode_ends  # learn_reward inside `if num_dones > 0`
    assert walker.ppo.truncation_as_terminal  # SB3 0.x: a time limit is terminal
    assert walker.prefppo.reward_normalized_obs  # r_hat_batch(self._last_obs), VecNormalize-d
    assert (walker.reward.max_epochs, walker.reward.batch_size, walker.reward.stop_accuracy) == (100, 128, 0.97)
    button = resolve_config("button-press", algo="prefppo", profile="bpref")
    assert (button.reward.max_epochs, button.pebble.recent_episodes, button.ppo.truncation_as_terminal) == (50, 0, True)
    assert button.steps == 3_000_000  # run_PrefPPO.sh
    # --algo ppo: the PPO baseline scripts (run_ppo.sh)
    ppo_button = resolve_config("button-press", algo="ppo", profile="bpref")
    assert (ppo_button.steps, ppo_button.prefppo.num_envs) == (4_000_000, 8)
    sweep = resolve_config("sweep-into", algo="ppo", profile="bpref")
    assert (sweep.steps, sweep.ppo.learning_rate, sweep.prefppo.num_envs, sweep.ppo.batch_size) == (4_000_000, 3e-5, 32, 256)
    # the paper profile keeps ours
    paper = resolve_config("walker-walk", algo="prefppo")
    assert (paper.pebble.recent_episodes, paper.pebble.reference_episodes) == (100, 10)
    assert not paper.prefppo.sessions_at_episode_ends and not paper.ppo.truncation_as_terminal
    assert not paper.prefppo.reward_normalized_obs


def _buffer_with_episodes(count: int, length: int = 10) -> ReplayBuffer:
    buffer = ReplayBuffer(1, 1, count * length)
    for episode in range(count):
        for t in range(length):
            buffer.add(np.array([episode], np.float32), np.zeros(1), 0.0, 0.0, np.array([episode], np.float32), False, t == length - 1)
    return buffer


def test_recent_episodes_zero_draws_segments_from_every_stored_episode():
    buffer = _buffer_with_episodes(150)
    rng = np.random.default_rng(0)
    recent = buffer.sample_segments(4000, 5, rng, recent_episodes=100).obs[:, 0, 0]
    every = buffer.sample_segments(4000, 5, rng, recent_episodes=0).obs[:, 0, 0]
    assert recent.min() == 50  # the last 100 episodes only
    assert every.min() == 0 and every.max() == 149


def test_sessions_at_episode_ends_count_k_from_the_last_session(tmp_path):
    """B-Pref's rule: after the first, a session only once K steps passed since the last one
    (its num_interactions, reset at each session), whatever first + i K says."""
    learner = make_learner(tmp_path, first=32_000, every=40_000, feedback=100)
    # Episodes end every 32k steps (32 envs x 1000 steps); sessions were held at 32k and 96k.
    state = LoopState(step=128_000, sessions=2, feedback_used=20)
    assert learner.session_due(state)  # ours: session 2 at 32k + 2 K = 112k, so at the next chance
    assert not learner.session_due(state, last_session_step=96_000)  # B-Pref: 32k since the last < K
    state.step = 160_000
    assert learner.session_due(state, last_session_step=96_000)
    state.sessions, state.feedback_used, state.step = 0, 0, 32_000  # the first is the schedule's either way
    assert learner.session_due(state, last_session_step=0)


def test_prefppo_holds_its_sessions_after_rollouts_that_end_episodes_with_the_option(tmp_path):
    import csv

    from tests.conftest import run_cli

    args = ["train", "toy/point-reach", "--algo", "prefppo", "--steps", "3600", "--no-progress", "--out", str(tmp_path),
            "--set", "episode_length=100", "--set", "ppo.n_steps=50", "--set", "prefppo.num_envs=8",
            "--set", "prefppo.unsup_steps=800", "--set", "pebble.session_every=400", "--set", "pebble.feedback=40",
            "--set", "pebble.queries_per_session=10", "--set", "pebble.segment_length=10", "--set", "eval_every=3600",
            "--set", "eval_episodes=1", "--set", "threads=1"]
    steps = {}
    for name, extra in (("ours", []), ("bpref", ["--set", "prefppo.sessions_at_episode_ends=true"])):
        done = run_cli(*args, "--name", name, *extra, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]
        with open(tmp_path / name / "sessions.csv", newline="") as f:
            steps[name] = [int(row["step"]) for row in csv.DictReader(f)]
    # Rollouts of 8 x 50 steps; every env ends an episode every second rollout (100 steps).
    assert steps["ours"] == [800, 1200, 1600, 2000]  # one rollout (400 >= K) apart
    assert steps["bpref"] == [800, 1600, 2400, 3200]  # only after rollouts that end episodes


def test_the_reward_sees_the_policys_normalised_observations_with_the_option(tmp_path):
    """``prefppo.reward_normalized_obs``: the stored query segments hold each step's normalised
    observation. Recorded runs keep the raw state beside it (toy: the position), so each
    segment's stored obs must be an affine map of its raw states (the running statistics barely
    move over 10 steps) that is not the identity."""
    pytest.importorskip("fastapi")
    from reedrl.human.server import open_run
    from tests.conftest import run_cli

    args = ["train", "toy/point-reach", "--algo", "prefppo", "--steps", "1600", "--no-progress", "--out", str(tmp_path),
            "--set", "episode_length=100", "--set", "ppo.n_steps=50", "--set", "prefppo.num_envs=8",
            "--set", "prefppo.unsup_steps=800", "--set", "pebble.session_every=400", "--set", "pebble.feedback=20",
            "--set", "pebble.queries_per_session=10", "--set", "pebble.segment_length=10", "--set", "eval_every=1600",
            "--set", "eval_episodes=1", "--set", "threads=1", "--set", "human.record=true", "--set", "human.clip_size=16"]
    for name, extra in (("raw", []), ("normalized", ["--set", "prefppo.reward_normalized_obs=true"])):
        done = run_cli(*args, "--name", name, *extra, timeout=600)
        assert done.returncode == 0, done.stderr[-2000:]
        store, _, _ = open_run(tmp_path / name)
        arrays = store.arrays(1)
        obs, raw = arrays["obs_1"].astype(np.float64), arrays["physics_1"].astype(np.float64)
        if name == "raw":
            np.testing.assert_allclose(obs, raw, atol=1e-6)
            continue
        assert np.abs(obs - raw).max() > 0.1
        for dim in range(raw.shape[-1]):
            slope, intercept = np.polyfit(raw[:, dim], obs[:, dim], 1)
            assert slope > 1.5  # divided by a std well below 1 (the point moves in [-1, 1])
            np.testing.assert_allclose(obs[:, dim], slope * raw[:, dim] + intercept, atol=0.05)
