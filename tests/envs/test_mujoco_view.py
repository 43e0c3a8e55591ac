"""Pixels and human labelling on your own MuJoCo env (issue 27, item 3): a gymnasium MuJoCo
task renders its own camera and restores (qpos, qvel); an env that cannot is refused in one
line before anything is written."""

from __future__ import annotations

import json

import numpy as np
import pytest

from reedrl.envs import make_env
from reedrl.envs import pixels as pixel_envs
from tests.conftest import TINY, run_cli

pytest.importorskip("mujoco")
TASK = "gym/Hopper-v5"


def test_a_gymnasium_mujoco_env_renders_frames_and_a_stored_state_renders_the_same_frame_again() -> None:
    from reedrl.envs import mujoco_view
    from reedrl.human.clips import Renderer, state_capture

    env = make_env(TASK, seed=0)
    env.reset(seed=0)
    assert pixel_envs.frame_shape(TASK, 50) == (3, 50, 50)
    first = pixel_envs.render_frame(env, 50)
    assert first.shape == (3, 50, 50) and first.dtype == np.uint8 and first.std() > 0  # a picture, not a blank
    rng = np.random.default_rng(0)
    states, frames = [], []
    for _ in range(20):
        env.step(rng.uniform(-1, 1, env.action_space.shape))
        states.append(state_capture(TASK)(env))
        frames.append(mujoco_view.render_rgb(env, 64))
    assert not np.array_equal(frames[0], frames[-1])  # the hopper moved
    # A clip renderer (another env of the task, as the labelling server builds it) restores each state.
    clips = Renderer(TASK, 64, env_seed=0, quality="full").render(np.stack(states))  # as the live env renders
    assert clips.shape == (20, 64, 64, 3)
    np.testing.assert_array_equal(clips, np.stack(frames))


def test_a_pixel_reward_trains_on_a_gymnasium_mujoco_task(tmp_path) -> None:
    done = run_cli("train", TASK, "--reward-obs", "pixels", "--steps", "700", "--out", str(tmp_path), "--name", "run",
                   "--no-progress", *TINY, "--set", "pebble.feedback=20", "--set", "reward.hidden_units=32",
                   "--set", "reward.image_channels=8", timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    config = json.loads((tmp_path / "run" / "config.json").read_text())["config"]
    assert config["reward"]["obs"] == "pixels" and config["task"] == TASK
    sessions = (tmp_path / "run" / "sessions.csv").read_text().splitlines()
    assert len(sessions) == 3  # a header and the sessions at steps 400 and 600, on frames
    from reedrl.data.preferences import PreferenceDataset

    log = PreferenceDataset.open(tmp_path / "run" / "preferences.log")
    assert log.num_labelled == 20 and log.frame_shape == (3, 50, 50)


@pytest.mark.parametrize("flags", [["--reward-obs", "pixels"], ["--teacher", "human"], ["--set", "human.record=true"]])
def test_pixels_and_human_labelling_on_an_env_that_is_not_mujoco_are_one_line_errors(tmp_path, flags) -> None:
    done = run_cli("train", "gym/Pendulum-v1", *flags, "--out", str(tmp_path), "--name", "run", "--no-progress")
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs a MuJoCo env" in lines[0] and "gym/Pendulum-v1" in lines[0], done.stderr
    assert not (tmp_path / "run").exists()


def test_a_recorded_gymnasium_mujoco_run_serves_clips_of_its_queries(tmp_path) -> None:
    pytest.importorskip("fastapi")
    from reedrl.human.server import open_run

    done = run_cli("train", TASK, "--steps", "500", "--out", str(tmp_path), "--name", "run", "--no-progress", *TINY,
                   "--set", "pebble.feedback=10", "--set", "human.record=true", "--set", "human.clip_size=32",
                   "--set", "env_kwargs.forward_reward_weight=2.0", timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    store, clips, _ = open_run(tmp_path / "run")
    assert store.meta()["env_kwargs"] == {"terminate_when_unhealthy": False, "forward_reward_weight": 2.0}
    arrays = store.arrays(1)
    assert arrays["physics_1"].shape == (20, 6 + 6)  # Hopper's (qpos, qvel) at each of the 20 steps
    path = clips.get(1, 1)
    assert path.is_file() and path.stat().st_size > 0  # an mp4 rendered from the stored states
