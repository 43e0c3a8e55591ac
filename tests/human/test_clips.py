"""Clips rendered from stored simulator states show what the env showed when it was there."""

from __future__ import annotations

import os

import numpy as np
import pytest

pytest.importorskip("fastapi")

from reedrl.envs import make_env  # noqa: E402
from reedrl.envs.pixels import _metaworld_rgb  # noqa: E402
from reedrl.human.clips import Renderer, state_capture  # noqa: E402
from reedrl.human.teacher import real_fps  # noqa: E402


def test_a_metaworld_clip_reproduces_the_live_frames_of_the_runs_task():
    os.environ.setdefault("MUJOCO_GL", "egl")
    task, env_seed, size = "metaworld/button-press-v3", 1234, 64
    env = make_env(task, seed=env_seed)
    env.reset(seed=7)
    capture = state_capture(task)
    rng = np.random.default_rng(0)
    states, live = [], []
    for _ in range(6):
        env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        states.append(capture(env))
        live.append(_metaworld_rgb(env.unwrapped, size, True)[::-1, ::-1].copy())
    # Another process (the labelling server) builds its own env from the run's env seed.
    frames = Renderer(task, size, env_seed=env_seed, quality="full").render(np.stack(states))  # as the live env renders
    assert frames.shape == (6, size, size, 3) and frames.dtype == np.uint8
    np.testing.assert_array_equal(frames, np.stack(live))
    assert not np.array_equal(frames[0], frames[-1])  # the arm moved: the frames are not all alike
    assert real_fps(task, env) == pytest.approx(1 / env.unwrapped.dt)


def test_the_render_pool_makes_the_clips_the_reference_thread_makes(tmp_path):
    """The pool of render processes (the fast path) and one thread of this process (the plain
    reference) write the same files, for a DMC task without multisampling (the default)."""
    from reedrl.human.clips import ClipCache, RendererSpec
    from reedrl.human.store import LabelStore, PostedQuery
    from tests.human.helpers import toy_pair

    os.environ.setdefault("MUJOCO_GL", "egl")
    task = "dmc/walker-walk"
    env = make_env(task, seed=0)
    env.reset(seed=0)
    capture, rng = state_capture(task), np.random.default_rng(0)
    physics = []
    for _ in range(12):
        env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        physics.append(capture(env))
    physics = np.stack(physics)
    store = LabelStore(tmp_path / "labels.sqlite")
    pair, _, _ = toy_pair(rng, 0, 1)
    [query] = store.post([PostedQuery(0, 0, 0, pair, physics[:6], physics[6:], swapped=False)])
    spec = RendererSpec(task, 48)
    files = {}
    for workers in (0, 2):
        cache = ClipCache(store, tmp_path / f"clips-{workers}", spec, fps=10.0, workers=workers)
        try:
            cache.prefetch(query).result(timeout=120)
            files[workers] = [cache.path(query, side).read_bytes() for side in (1, 2)]
            assert len(cache.seconds) == 2  # one task per clip
        finally:
            cache.close()
    assert files[0] == files[2]
    assert files[0][0] != files[0][1]  # two different segments
