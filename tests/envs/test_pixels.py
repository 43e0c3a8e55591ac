import os

# dm_control and mujoco read MUJOCO_GL when they first make a context; a headless machine
# needs EGL (or OSMesa). setdefault: a caller's own choice wins.
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from reedrl.envs import make_env  # noqa: E402
from reedrl.envs.pixels import frame_shape, render_frame, to_grayscale  # noqa: E402
from reedrl.errors import ConfigError  # noqa: E402


def _rendered_env(name: str):
    env = make_env(name, seed=0, episode_length=20)
    env.reset(seed=0)
    try:
        render_frame(env, 16)
    except ConfigError:
        raise
    except Exception as error:  # no OpenGL backend on this machine
        pytest.skip(f"offscreen rendering unavailable: {type(error).__name__}: {error}")
    return env


@pytest.fixture(scope="module")
def walker():
    return _rendered_env("walker-walk")


@pytest.fixture(scope="module")
def button():
    return _rendered_env("button-press")


def test_frame_shape_per_suite():
    assert frame_shape("walker-walk", 50) == (3, 50, 50)
    assert frame_shape("metaworld_button-press-v2", 32) == (1, 32, 32)
    with pytest.raises(ConfigError, match="no image observations"):
        frame_shape("toy/point-reach")
    with pytest.raises(ConfigError, match="size"):
        frame_shape("walker-walk", 0)


def test_to_grayscale_is_bt601_luma():
    rgb = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255], [10, 20, 30]]],
                   dtype=np.uint8)
    expected = [76, 150, 29, 255, round(0.299 * 10 + 0.587 * 20 + 0.114 * 30)]
    np.testing.assert_array_equal(to_grayscale(rgb), [expected])


def _assert_frame_behaviour(env, channels: int):
    frame = render_frame(env, 50)
    assert frame.shape == (channels, 50, 50) and frame.dtype == np.uint8
    assert frame.std() > 5  # a real scene, not a blank buffer
    np.testing.assert_array_equal(render_frame(env, 50), frame)  # rendering is a pure read
    # Rendering does not disturb the simulation: same seed + actions -> same obs with or
    # without frames in between, and the frames of equal states are equal.
    action = np.full(env.action_space.shape, 0.5, dtype=np.float32)
    env.reset(seed=3)
    first = render_frame(env, 50)
    moved = [env.step(action)[0] for _ in range(5)]
    after = render_frame(env, 50)
    env.reset(seed=3)
    again = render_frame(env, 50)
    plain = [env.step(action)[0] for _ in range(5)]
    np.testing.assert_array_equal(moved, plain)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, after)  # the body moved in view
    return frame


def test_dmc_frames_are_rgb(walker):
    _assert_frame_behaviour(walker, 3)
    frame = render_frame(walker, 50)
    assert not np.array_equal(frame[0], frame[2])  # colour, not gray
    raw = walker.dmc_env.physics.render(height=50, width=50, camera_id=0)
    np.testing.assert_array_equal(frame, raw.transpose(2, 0, 1))


def test_metaworld_frames_are_grayscale_and_upright(button):
    _assert_frame_behaviour(button, 1)
    # The corner camera is mounted upside down; turned upright, the flat background fills
    # the top rows and the textured table top the bottom rows (checked by eye at 160x160).
    button.reset(seed=0)
    frame = render_frame(button, 50)[0]
    background = np.bincount(frame.ravel()).argmax()
    assert (frame[:8] == background).mean() > 0.5
    assert (frame[-8:] == background).mean() < 0.1


def test_toy_env_cannot_render():
    with pytest.raises(ConfigError, match="no image observations"):
        render_frame(make_env("toy/point-reach", seed=0), 50)


def test_metaworld_shadows_off_changes_only_lighting(button):
    button.reset(seed=0)
    lit, flat = render_frame(button, 50), render_frame(button, 50, shadows=False)
    assert flat.shape == lit.shape and not np.array_equal(flat, lit)
    # Same view: most pixels agree closely; shadows only darken some.
    assert np.mean(np.abs(flat.astype(int) - lit.astype(int)) <= 8) > 0.5
    np.testing.assert_array_equal(render_frame(button, 50), lit)  # cached renderers separate
