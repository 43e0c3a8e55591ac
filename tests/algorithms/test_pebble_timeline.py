"""The PEBBLE timeline as the loop runs it (SPEC.md, "PEBBLE (SAC)"), observed at loop level.

Each test wraps a component of a real toy run and records what the loop asks of it, step by
step, so a change of the schedule (a reset at the wrong time, the intrinsic reward outside the
unsupervised phase, a session without relabel, ``done`` stored as the terminal flag) fails here.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from reedrl.algorithms.pebble import LoopState, PebbleLoop
from reedrl.runs.presets import resolve_config
from reedrl.runs.train import build_components, new_run

STEPS = 2100  # toy: 500 seed steps, 500 unsupervised, sessions at 1000, 1500, 2000
TERMINATE_AT = 1234  # a step at which the wrapped env reports a termination (the toy only truncates)


class Recorder:
    """Collects (event, step) pairs from wrapped component methods."""

    def __init__(self, state: LoopState) -> None:
        self.state, self.events = state, []

    def wrap(self, owner, name: str) -> None:
        original = getattr(owner, name)

        def wrapped(*args, **kwargs):
            self.events.append((name, self.state.step))
            return original(*args, **kwargs)

        setattr(owner, name, wrapped)

    def steps(self, label: str) -> list[int]:
        return [step for event, step in self.events if event == label]

    def index(self, label: str, step: int) -> int:
        return self.events.index((label, step))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One toy PEBBLE run with its agent, buffer, env and batch sampling recorded."""
    config = resolve_config("toy/point-reach", algo="pebble", overrides={
        "steps": STEPS, "threads": 1, "eval_episodes": 1, "eval_every": 10_000, "checkpoint_every": 10_000,
        "pebble.feedback": 60, "pebble.queries_per_session": 20})
    parts = build_components(config, new_run(config, tmp_path_factory.mktemp("run")), resume=False)
    state = LoopState()
    recorder = Recorder(state)
    for name in ("reset_critic", "update", "soft_update_target"):
        recorder.wrap(parts.agent, name)
    recorder.wrap(parts.buffer, "relabel")
    flags = []  # (terminated, truncated) of every env step, in order
    env_step = parts.env.step

    def step(action):
        obs, reward, terminated, truncated, info = env_step(action)
        terminated = terminated or state.step == TERMINATE_AT
        flags.append((terminated, truncated))
        return obs, reward, terminated, truncated, info

    parts.env.step = step
    sessions = []
    loop = PebbleLoop(parts, state, lambda name, s, data: sessions.append(s.step) if name == "session" else None)
    sample_batch = loop._sample_batch

    def sample(intrinsic: bool = False):
        recorder.events.append(("intrinsic" if intrinsic else "extrinsic", state.step))
        return sample_batch(intrinsic=intrinsic)

    loop._sample_batch = sample
    loop.run()
    return config, parts, recorder, sessions, np.asarray(flags)


def test_reset_updates_follow_bpref_update_after_reset(recorded):
    """B-Pref ``update_after_reset`` (agent/sac.py): ``reset_update`` updates, the actor and the
    critic target on the schedules of the loop's own index (so the target moves every
    ``critic_target_update_frequency``-th of them, not at every one because they share a step), and
    no regular update at that step."""
    config, _, recorder, _, _ = recorded
    first = config.pebble.first_session_step
    assert first % config.sac.critic_target_update_every == 0  # the case where the old loop moved it 101 times
    updates = Counter(recorder.steps("update"))
    polyak = Counter(recorder.steps("soft_update_target"))
    assert updates[first] == config.pebble.reset_updates
    period = config.sac.critic_target_update_every
    assert polyak[first] == len(range(0, config.pebble.reset_updates, period))
    # every other step: one update, and a target step when the step is on the period
    assert all(updates[t] == 1 for t in range(config.pebble.num_seed_steps, STEPS) if t != first)
    assert all(polyak[t] == (t % period == 0) for t in range(config.pebble.num_seed_steps, STEPS) if t != first)


def test_critic_is_reset_exactly_once_after_the_first_relabel(recorded):
    config, _, recorder, _, _ = recorded
    first = config.pebble.first_session_step
    assert recorder.steps("reset_critic") == [first]
    reset = recorder.index("reset_critic", first)
    assert recorder.index("relabel", first) < reset  # the new critic learns r_hat, not zeros
    assert all(i > reset for i, event in enumerate(recorder.events) if event == ("update", first))


def test_intrinsic_reward_exactly_in_the_unsupervised_phase(recorded):
    config, _, recorder, _, _ = recorded
    seed, first = config.pebble.num_seed_steps, config.pebble.first_session_step
    assert recorder.steps("intrinsic") == list(range(seed, first))
    assert min(recorder.steps("extrinsic")) == first
    assert recorder.steps("update")[0] == seed  # random actions and no update before


def test_every_session_relabels_the_buffer(recorded):
    config, _, recorder, sessions, _ = recorded
    first, every = config.pebble.first_session_step, config.pebble.session_every
    assert sessions == list(range(first, STEPS, every)) == [1000, 1500, 2000]
    assert recorder.steps("relabel") == sessions


def test_the_buffer_stores_terminated_not_done(recorded):
    _, parts, _, _, flags = recorded
    terminated, truncated = flags[:, 0], flags[:, 1]
    assert terminated.sum() == 1 and truncated.sum() >= 5  # both kinds of episode end happened
    np.testing.assert_array_equal(parts.buffer.terminated[:STEPS].astype(bool).ravel(), terminated)
