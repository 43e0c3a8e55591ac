"""A tiny deterministic task for fast learning tests: a point moving to a goal in the plane.

Not a benchmark. Its reward is dense and simple, so SAC and PEBBLE learn it in a few thousand
steps with small networks, which makes "the trainer learns" tests quick and reliable.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

GOAL = np.array([0.5, -0.5], dtype=np.float32)


class PointReach(gym.Env):
    """obs = position ``(2,)`` in [-1, 1]^2; action = velocity ``(2,)`` in [-1, 1];
    ``x' = clip(x + 0.1 a)``; reward = ``-||x' - goal||``; a random start in the square.
    Random policies score about -40 per 50-step episode, good ones about -5."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._position = np.zeros(2, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._position = self.np_random.uniform(-1.0, 1.0, size=2).astype(np.float32)
        return self._position.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        step = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0) * 0.1
        self._position = np.clip(self._position + step, -1.0, 1.0).astype(np.float32)
        reward = -float(np.linalg.norm(self._position - GOAL))
        return self._position.copy(), reward, False, False, {}


SUITE = "toy"
EPISODE_LENGTH = 50


class ToyEnv(gym.Wrapper):
    """Adds the time limit and the ``task_name``/``suite``/``episode_length`` every reedrl env has."""

    def __init__(self, env: gym.Env, name: str, seed: int, episode_length: int) -> None:
        super().__init__(env)
        self.task_name, self.suite, self.episode_length = name, SUITE, episode_length
        self._t = 0
        self.env.reset(seed=seed)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        self._t = 0
        return self.env.reset(seed=seed, options=options)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, _, info = self.env.step(action)
        self._t += 1
        return obs, reward, terminated, self._t >= self.episode_length, info


def task_entries() -> list:
    from reedrl.envs.spec import TaskEntry, check_episode_length

    def build(seed: int, episode_length: int | None) -> ToyEnv:
        return ToyEnv(PointReach(), f"{SUITE}/point-reach", seed, check_episode_length(episode_length, EPISODE_LENGTH))

    return [TaskEntry(name=f"{SUITE}/point-reach", suite=SUITE, aliases=("point-reach",), build=build)]
