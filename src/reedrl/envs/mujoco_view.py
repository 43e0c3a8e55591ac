"""Frames and simulator states of a gymnasium MuJoCo env (``gym/Hopper-v5``, a factory's).

A pixel reward model (``reward.obs=pixels``) needs a frame of every step, and the human
teacher needs to store a step's simulator state and render it again later as a clip. DMC and
Meta-World have their own paths (:mod:`reedrl.envs.pixels`, :mod:`reedrl.human.clips`); any
other task can do both exactly when its env is a MuJoCo env -- its ``unwrapped`` has a
``mujoco.MjModel`` ``model``, a ``mujoco.MjData`` ``data`` and ``set_state(qpos, qvel)``, as
gymnasium's ``MujocoEnv`` (HalfCheetah, Hopper, Walker2d, Ant, Humanoid, ...) has. The state is
``(qpos, qvel)``, which is what ``set_state`` restores; the frame is the env's own camera (its
``default_camera_config``: Hopper's tracks the torso) rendered off-screen at the size asked,
RGB as for DMC. Any other env gets a one-line :class:`~reedrl.errors.ConfigError` saying why.
"""

from __future__ import annotations

import atexit
import weakref
from typing import Any

import numpy as np

from reedrl.errors import ConfigError

# MujocoEnv -> {size: _View}; weak keys so a dropped env frees its GL context.
_VIEWS: weakref.WeakKeyDictionary[Any, dict[int, _View]] = weakref.WeakKeyDictionary()


def is_mujoco_env(env: Any) -> bool:
    """Whether ``env.unwrapped`` has MuJoCo's model and data and can restore (qpos, qvel)."""
    unwrapped = getattr(env, "unwrapped", env)
    try:
        import mujoco
    except ImportError:
        return False
    return (isinstance(getattr(unwrapped, "model", None), mujoco.MjModel)
            and isinstance(getattr(unwrapped, "data", None), mujoco.MjData)
            and callable(getattr(unwrapped, "set_state", None)))


def require_mujoco_env(env: Any, task: str, what: str) -> Any:
    """``env.unwrapped`` when it is a MuJoCo env, else a one-line error naming ``what`` needs it."""
    if not is_mujoco_env(env):
        kind = type(getattr(env, "unwrapped", env)).__name__
        raise ConfigError(
            f"{what} on {task} needs a MuJoCo env (model, data and set_state(qpos, qvel), as gymnasium's MujocoEnv "
            f"has) to render frames and restore states; its env is a {kind}"
        )
    return env.unwrapped


def get_state(env: Any) -> np.ndarray:
    """``concat(qpos, qvel)`` float64 of a MuJoCo env (see :func:`set_state`)."""
    data = env.unwrapped.data
    return np.concatenate([data.qpos, data.qvel]).astype(np.float64)


def set_state(env: Any, state: np.ndarray) -> None:
    """Restore what :func:`get_state` read (``set_state`` runs ``mj_forward``: bodies and cameras move)."""
    unwrapped = env.unwrapped
    nq = unwrapped.model.nq
    state = np.asarray(state, np.float64)
    unwrapped.set_state(state[:nq], state[nq:])


def render_rgb(env: Any, size: int) -> np.ndarray:
    """The MuJoCo env's current state from its own camera: uint8 ``(size, size, 3)``.

    Rendered from a scratch copy of the state whose body positions are computed for it
    (``mj_kinematics``): after ``mj_step`` the env's own ``data`` still holds the positions of
    the step's last substep start, and computing them there would change what an env that
    reads them before its next step (Ant's ``get_body_com``) sees. The env is left untouched."""
    unwrapped = env.unwrapped
    views = _VIEWS.setdefault(unwrapped, {})
    if size not in views:
        views[size] = _View(unwrapped, size)
    return views[size].render(unwrapped.data)


class _View:
    """A renderer of one size on an env's model, with the camera gymnasium's MujocoRenderer
    sets up (a free camera looking at the geoms' median, then the env's
    ``default_camera_config``), and the scratch data it renders from."""

    def __init__(self, unwrapped: Any, size: int) -> None:
        import mujoco

        model = unwrapped.model
        # The offscreen buffer must hold the frame; the model's default is 640x480.
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), size)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), size)
        self.model, self.scratch = model, mujoco.MjData(model)
        self.renderer = mujoco.Renderer(model, size, size)
        # Freed before mujoco's own EGL teardown at exit (atexit is LIFO), as Meta-World's.
        atexit.register(_close_if_alive, weakref.ref(self.renderer))
        self._copy(unwrapped.data)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.fixedcamid = -1
        self.camera.lookat[:] = np.median(self.scratch.geom_xpos, axis=0)
        self.camera.distance = model.stat.extent
        own = getattr(unwrapped, "mujoco_renderer", None)
        for key, value in (getattr(own, "default_cam_config", None) or {}).items():
            if isinstance(value, np.ndarray):
                getattr(self.camera, key)[:] = value
            else:
                setattr(self.camera, key, value)

    def _copy(self, data: Any) -> None:
        import mujoco

        scratch = self.scratch
        scratch.qpos[:], scratch.qvel[:] = data.qpos, data.qvel
        scratch.mocap_pos[:], scratch.mocap_quat[:] = data.mocap_pos, data.mocap_quat
        mujoco.mj_kinematics(self.model, scratch)
        mujoco.mj_camlight(self.model, scratch)

    def render(self, data: Any) -> np.ndarray:
        self._copy(data)
        self.renderer.update_scene(self.scratch, camera=self.camera)
        return np.ascontiguousarray(self.renderer.render())


def _close_if_alive(reference: weakref.ref) -> None:
    renderer = reference()
    if renderer is not None:
        renderer.close()
