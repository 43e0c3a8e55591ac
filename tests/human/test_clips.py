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
    frames = Renderer(task, size, env_seed=env_seed).render(np.stack(states))
    assert frames.shape == (6, size, size, 3) and frames.dtype == np.uint8
    np.testing.assert_array_equal(frames, np.stack(live))
    assert not np.array_equal(frames[0], frames[-1])  # the arm moved: the frames are not all alike
    assert real_fps(task, env) == pytest.approx(1 / env.unwrapped.dt)
