"""The PEBBLE timeline as the loop runs it (SPEC.md, "PEBBLE (SAC)"), observed at loop level.

Each test wraps a component of a real toy run and records what the loop asks of it, step by
step, so a change of the schedule (a reset at the wrong time, the intrinsic reward outside the
unsupervised phase, a session without relabel, ``done`` stored as the terminal flag) fails here.
"""

from __future__ import annotations

from collections import Counter

from reedrl.algorithms.pebble import LoopState, PebbleLoop
from reedrl.experiments.presets import resolve_config
from reedrl.experiments.run import build_components, new_run

STEPS = 1400  # toy: 500 seed steps, 500 unsupervised, first session at 1000, then every 500


def toy_parts(tmp_path, **overrides):
    config = resolve_config("toy/point-reach", algo="pebble", overrides={
        "steps": STEPS, "threads": 1, "eval_episodes": 1, "eval_every": 10_000, "checkpoint_every": 10_000, **overrides})
    return config, build_components(config, new_run(config, tmp_path), resume=False)


class Recorder:
    """Collects (event, step) pairs from wrapped component methods."""

    def __init__(self, state: LoopState) -> None:
        self.state, self.events = state, []

    def wrap(self, owner, name: str, label: str | None = None):
        original = getattr(owner, name)

        def wrapped(*args, **kwargs):
            self.events.append((label or name, self.state.step))
            return original(*args, **kwargs)

        setattr(owner, name, wrapped)

    def steps(self, label: str) -> list[int]:
        return [step for event, step in self.events if event == label]


def run_recorded(tmp_path, **overrides):
    config, parts = toy_parts(tmp_path, **overrides)
    state = LoopState()
    recorder = Recorder(state)
    recorder.wrap(parts.agent, "reset_critic")
    recorder.wrap(parts.agent, "update")
    recorder.wrap(parts.agent, "soft_update_target")
    recorder.wrap(parts.buffer, "relabel")
    loop = PebbleLoop(parts, state, lambda *a: None)
    sessions = []
    loop.emit = lambda name, s, data: sessions.append(s.step) if name == "session" else None
    original_sample = loop._sample_batch

    def sample_batch(intrinsic: bool = False):
        recorder.events.append(("intrinsic" if intrinsic else "extrinsic", state.step))
        return original_sample(intrinsic=intrinsic)

    loop._sample_batch = sample_batch
    loop.run()
    return config, parts, recorder, sessions


def test_reset_updates_follow_bpref_update_after_reset(tmp_path):
    """B-Pref ``update_after_reset`` (agent/sac.py): ``reset_update`` updates, the actor and the
    critic target on the schedules of the loop's own index (so the target moves every
    ``critic_target_update_frequency``-th of them, not at every one because they share a step), and
    no regular update at that step."""
    config, parts, recorder, _ = run_recorded(tmp_path)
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
