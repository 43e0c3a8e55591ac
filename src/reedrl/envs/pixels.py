"""Image observations for the reward model: 50x50 renders, RGB for DMC, grayscale for Meta-World
(RGB for the MuJoCo envs of other suites, :mod:`reedrl.envs.mujoco_view`).

SPEC.md ("Image observations"): the REED image experiments feed the *reward model* 50x50
frames, RGB for DMC and grayscale for Meta-World; the policy keeps acting on state. Frames are
uint8, channels first: ``(3, size, size)`` for DMC, ``(1, size, size)`` for Meta-World.

Rendering needs an OpenGL backend chosen through ``MUJOCO_GL`` *before* dm_control / mujoco
create their first context; headless machines use ``MUJOCO_GL=egl`` (or ``osmesa``).

- DMC: ``physics.render(size, size, camera_id=0)``, the suite's default tracking camera (what
  dmc2gym's ``from_pixels`` renders).
- Meta-World: a ``mujoco.Renderer`` on the sawyer env's own ``model``/``data`` (one renderer per
  env and size, cached, so no GL context is made per frame), camera ``"corner"``: the fixed
  three-quarter view that shows the arm, the object and the goal area in every task. That
  camera's up-vector in the metaworld XML points down, so its raw image is upside down; we
  rotate it by 180 degrees. Grayscale is ITU-R BT.601 luma, ``Y = 0.299 R + 0.587 G +
  0.114 B`` rounded to the nearest integer (the weights PIL's ``convert("L")`` and
  torchvision's ``rgb_to_grayscale`` use).

Measured on a 2-core CPU with Mesa EGL (llvmpipe), 50x50, steady state: DMC walker 24 ms,
cheetah 26 ms, quadruped 44 ms a frame; Meta-World button-press / sweep-into ~107 ms a frame
with shadows and reflections (mujoco's default), ~25 ms with ``shadows=False``.
"""

from __future__ import annotations

import atexit
import os
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from reedrl.envs import dmc, metaworld_tasks, toy
from reedrl.envs.mujoco_view import render_rgb, require_mujoco_env
from reedrl.envs.registry import canonical_task_name
from reedrl.errors import ConfigError

IMAGE_SIZE = 50
"""Frame height and width: SPEC.md "Image observations: 50x50 renders"."""

METAWORLD_CAMERA = "corner"
"""Meta-World camera (see the module docstring for why this one)."""

LUMA_WEIGHTS = np.array([0.299, 0.587, 0.114], dtype=np.float32)
"""ITU-R BT.601 luma weights for R, G, B."""

_CHANNELS = {dmc.SUITE: 3, metaworld_tasks.SUITE: 1}


@dataclass(frozen=True)
class PixelConfig:
    """How the training env is rendered for a pixel reward model (``reward.obs=pixels``)."""

    size: int = IMAGE_SIZE
    """Frame height and width (paper App. "Train Hyper-parameters": 50x50)."""
    shadows: bool = True
    """Meta-World only: mujoco's default shadows and reflections (on). Off renders ~4x faster
    on a software renderer (measured 104 -> 25 ms a frame) without those cues; the paper does
    not say, so the default keeps the simulator's look. DMC ignores it."""

    def __post_init__(self) -> None:
        _check_size(self.size)


def default_gl_backend() -> None:
    """Choose headless EGL rendering (``MUJOCO_GL=egl``) unless the caller chose a backend.

    Must run before dm_control or mujoco is first imported (they read ``MUJOCO_GL`` then);
    reedrl imports them lazily, so the CLI calls this before it resolves a pixel run's task.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")

# sawyer env -> {(size, shadows): mujoco.Renderer}; weak keys so a dropped env frees its GL
# context.
_RENDERERS: weakref.WeakKeyDictionary[Any, dict[tuple[int, bool], Any]] = weakref.WeakKeyDictionary()


def frame_shape(task_name: str, size: int = IMAGE_SIZE) -> tuple[int, int, int]:
    """``(channels, size, size)`` of the frames :func:`render_frame` makes for ``task_name``.

    ``task_name`` may be any alias ``make_env`` accepts. Raises ``ConfigError`` for a suite
    without image observations (the toy suite) or a non-positive ``size``.
    """
    _check_size(size)
    suite = canonical_task_name(task_name).partition("/")[0]
    if suite == toy.SUITE:
        raise ConfigError(
            f"task {task_name!r}: suite {suite!r} has no image observations "
            f"(DMC, Meta-World and MuJoCo envs of other suites have: {', '.join(sorted(_CHANNELS))}, gym/...)"
        )
    # Any other suite renders RGB when its env is a MuJoCo env (reedrl.envs.mujoco_view; the
    # run's checks build the env and say so when it is not).
    return (_CHANNELS.get(suite, 3), size, size)


def render_frame(env: Any, size: int = IMAGE_SIZE, *, shadows: bool = True) -> np.ndarray:
    """Render the env's current state as a uint8 frame ``(C, size, size)``, channels first.

    ``env`` is one returned by ``reedrl.envs.make_env``: C = 3 (RGB) for DMC, C = 1 (luma)
    for Meta-World, C = 3 for a MuJoCo env of another suite (``gym/Hopper-v5``, its own camera,
    :mod:`reedrl.envs.mujoco_view`). Rendering does not change the simulation state. ``shadows=False`` turns
    off Meta-World's shadows and reflections (mujoco's defaults, on): ~4x faster on a
    software renderer (104 -> 25 ms a frame measured), at the cost of those cues.
    DMC ignores it.
    """
    _check_size(size)
    suite = getattr(env, "suite", None)
    if suite == dmc.SUITE:
        rgb = env.dmc_env.physics.render(height=size, width=size, camera_id=0)
        return np.ascontiguousarray(rgb.transpose(2, 0, 1))
    if suite == metaworld_tasks.SUITE:
        rgb = _metaworld_rgb(env.unwrapped, size, shadows)
        return to_grayscale(rgb[::-1, ::-1])[None]  # 180-degree turn: the camera is upside down
    if suite == toy.SUITE:
        raise ConfigError(f"render_frame: env suite {suite!r} has no image observations")
    require_mujoco_env(env, getattr(env, "task_name", str(suite)), "reward.obs=pixels")
    return np.ascontiguousarray(render_rgb(env, size).transpose(2, 0, 1))


def to_grayscale(rgb: np.ndarray) -> np.ndarray:
    """uint8 ``(..., H, W, 3)`` RGB -> uint8 ``(..., H, W)`` BT.601 luma, rounded."""
    luma = rgb.astype(np.float32) @ LUMA_WEIGHTS
    return np.clip(np.rint(luma), 0, 255).astype(np.uint8)


def _metaworld_rgb(sawyer: Any, size: int, shadows: bool) -> np.ndarray:
    """uint8 ``(size, size, 3)`` from the sawyer env's model/data through a cached renderer."""
    import mujoco

    renderers = _RENDERERS.setdefault(sawyer, {})
    renderer = renderers.get((size, shadows))
    if renderer is None:
        # The offscreen buffer (640x480 in metaworld's XML) bounds the frame size.
        limit = min(sawyer.model.vis.global_.offwidth, sawyer.model.vis.global_.offheight)
        if size > limit:
            raise ConfigError(f"render size {size} exceeds the model's offscreen buffer ({limit})")
        renderer = renderers[size, shadows] = mujoco.Renderer(sawyer.model, size, size)
        # Scene render flags persist across update_scene calls, so setting them once suffices.
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = shadows
        # Registered after the renderer's GL context (and mujoco's own EGL teardown hook), so
        # it runs before that teardown (atexit is LIFO): freeing a context once its display is
        # gone prints EGL_BAD_DISPLAY noise at exit.
        atexit.register(_close_if_alive, weakref.ref(renderer))  # weak: envs may be dropped
    renderer.update_scene(sawyer.data, camera=METAWORLD_CAMERA)
    return renderer.render()


def _close_if_alive(reference: weakref.ref) -> None:
    renderer = reference()
    if renderer is not None:
        renderer.close()


def close_renderers() -> None:
    """Free the cached Meta-World renderers (their GL contexts); later renders make new ones."""
    for renderers in list(_RENDERERS.values()):
        for renderer in renderers.values():
            renderer.close()
        renderers.clear()


def _check_size(size: int) -> None:
    if not isinstance(size, int | np.integer) or size <= 0:
        raise ConfigError(f"size must be a positive integer, got {size!r}")
