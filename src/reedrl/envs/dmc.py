"""DeepMind Control Suite tasks as gymnasium envs with flat float32 state observations.

Matches the dmc2gym setup B-Pref trains on: action repeat 1, 1000 steps per episode, actions
in ``[-1, 1]`` rescaled linearly to the task's action spec, observations the task's
observation dict flattened in its own key order. ``terminated`` is always False (no suite
task ends early, except ``lqr``, whose goal state is a true terminal); ``truncated`` is True
at the time limit.

dm_control is imported on first use, not when reedrl is imported: dm_control fixes its OpenGL
backend from ``MUJOCO_GL`` at import time, so a caller that renders later (``MUJOCO_GL=egl``)
must be able to set it before the first env is built. Nothing here renders.

Known dm_control 1.0.28 limits: ``quadruped-escape`` and ``quadruped-fetch`` upload their
random terrain to a rendering context on every reset, so they need a working OpenGL backend
even for state observations.
"""

from __future__ import annotations

import functools
import warnings
from typing import Any

import gymnasium as gym
import numpy as np

from reedrl.envs.spec import TaskEntry, action_rescaler, check_episode_length, check_seed

SUITE = "dmc"

EPISODE_LENGTH = 1000
"""Steps per episode: the DMC default horizon with action repeat 1, as B-Pref (dmc2gym
``episode_length=1000``, ``frame_skip=1``) and SPEC.md ("episode length 1000") use."""

@functools.cache
def _suite() -> Any:
    """``dm_control.suite``, imported once; silences the GLFW "no DISPLAY" warning it emits
    on headless machines when ``MUJOCO_GL`` is unset (it probes GLFW first)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", module=r"glfw(\.|$)")
        from dm_control import suite
    return suite


def task_entries() -> list[TaskEntry]:
    """One :class:`TaskEntry` per ``dm_control.suite.ALL_TASKS`` task, named ``dmc/<domain>-<task>``."""
    entries = []
    for domain, task in _suite().ALL_TASKS:
        short = f"{domain}-{task}"
        entries.append(
            TaskEntry(
                name=f"{SUITE}/{short}",
                suite=SUITE,
                # "walker-walk" and B-Pref's "walker_walk" (the registry folds "_" into "-").
                aliases=(short,),
                build=functools.partial(_build, domain, task),
            )
        )
    return entries


def _build(domain: str, task: str, seed: int, episode_length: int | None) -> DMCEnv:
    return DMCEnv(domain, task, seed=seed, episode_length=episode_length)


class DMCEnv(gym.Env[np.ndarray, np.ndarray]):
    """One dm_control suite task. Observation ``(obs_dim,)`` float32, action ``(act_dim,)`` in [-1, 1].

    ``seed`` seeds the task's random stream (initial states), like dmc2gym's
    ``task_kwargs={"random": seed}``; ``reset(seed=s)`` reseeds it, ``reset()`` continues it.
    ``dmc_env`` is the underlying ``dm_control.rl.control.Environment`` (e.g. for rendering).
    """

    metadata: dict[str, Any] = {"render_modes": []}
    suite: str = SUITE

    def __init__(
        self, domain: str, task: str, seed: int, episode_length: int | None = None
    ) -> None:
        seed = check_seed(seed)
        self.task_name = f"{SUITE}/{domain}-{task}"
        self.episode_length = check_episode_length(episode_length, EPISODE_LENGTH)
        # Our own counter enforces the time limit, so dm_control's is switched off; its LAST
        # step then only ever means a true terminal (lqr), never a silent auto-reset.
        self.dmc_env = _suite().load(
            domain, task, task_kwargs={"random": seed, "time_limit": float("inf")}
        )
        _prime_quadruped_sensor_cache(self.dmc_env.physics)

        obs_spec = self.dmc_env.observation_spec()
        # Fixed key order (the task's own, as dmc2gym concatenates it), read once.
        self._obs_keys = tuple(obs_spec)
        obs_dim = sum(int(np.prod(spec.shape)) for spec in obs_spec.values())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)

        action_spec = self.dmc_env.action_spec()
        self._action_shape = action_spec.shape
        self.action_space = gym.spaces.Box(-1.0, 1.0, action_spec.shape, np.float32, seed=seed)
        self._to_env_action = action_rescaler(action_spec.minimum, action_spec.maximum)

        self._steps = 0
        self._needs_reset = True

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``seed`` reseeds the task stream (bit-identical across instances)."""
        if seed is not None:
            seed = check_seed(seed, "reset seed")
            super().reset(seed=seed)
            self.dmc_env.task.random.seed(seed)
        time_step = self.dmc_env.reset()
        self._steps = 0
        self._needs_reset = False
        return self._flatten(time_step.observation), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one action ``(act_dim,)`` in [-1, 1]; return the ground-truth task reward."""
        if self._needs_reset:
            raise RuntimeError(
                f"{self.task_name}: call reset() before step() (episode over or not started)"
            )
        action = np.asarray(action, dtype=np.float64)
        # dm_control copies actions into ctrl with broadcasting, so a wrong shape would
        # otherwise pass silently.
        if action.shape != self._action_shape:
            raise ValueError(
                f"{self.task_name}: action shape {action.shape} != {self._action_shape}"
            )
        time_step = self.dmc_env.step(self._to_env_action(action))
        self._steps += 1
        terminated = time_step.last()
        truncated = self._steps >= self.episode_length and not terminated
        self._needs_reset = terminated or truncated
        return (
            self._flatten(time_step.observation),
            float(time_step.reward),
            terminated,
            truncated,
            {},
        )

    def close(self) -> None:
        self.dmc_env.close()

    def _flatten(self, observation: dict[str, Any]) -> np.ndarray:
        """Concatenate the observation dict in the fixed key order -> ``(obs_dim,)`` float32."""
        return np.concatenate(
            [np.ravel(observation[key]) for key in self._obs_keys], dtype=np.float32
        )


def _prime_quadruped_sensor_cache(physics: Any) -> None:
    """Fill quadruped's sensor-name cache with ``np.isin`` so its observations never reach the
    ``np.in1d`` call (removed in numpy 2.4) inside dm_control 1.0.28's ``_get_sensor_names``."""
    cache = getattr(physics, "_sensor_types_to_names", None)
    if cache is None:  # not a quadruped physics
        return
    from dm_control.mujoco.wrapper.mjbindings import enums

    sensor = enums.mjtSensor
    # The exact argument tuples quadruped.Physics passes (force_torque, imu, rangefinder).
    for sensor_types in (
        (sensor.mjSENS_FORCE, sensor.mjSENS_TORQUE),
        (sensor.mjSENS_GYRO, sensor.mjSENS_ACCELEROMETER),
        (sensor.mjSENS_RANGEFINDER,),
    ):
        ids = np.flatnonzero(np.isin(physics.model.sensor_type, sensor_types))
        cache[sensor_types] = [physics.model.id2name(int(i), "sensor") for i in ids]
