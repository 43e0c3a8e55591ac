"""Gymnasium wrappers around a learned reward, for training with any RL library.

>>> import gymnasium, stable_baselines3
>>> from reedrl.wrappers import LearnedReward
>>> env = LearnedReward(gymnasium.make("Hopper-v5"), "runs/Hopper-v5-pebble-s0")
>>> stable_baselines3.SAC("MlpPolicy", env).learn(10_000)
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from reedrl.api import LearnedRewardFunction, load_reward
from reedrl.envs.spec import action_normaliser
from reedrl.errors import ConfigError, RunWarning

__all__ = ["LearnedReward"]


class LearnedReward(gym.Wrapper):
    """``env`` with its reward replaced by run ``run_dir``'s learned reward r_hat(s_t, a_t).

    ``env`` is either a reedrl env (``reedrl.make_env``) or the task's own gymnasium env
    (``gymnasium.make("Hopper-v5")``): observations are flattened to the state vector the
    reward saw and actions mapped from the env's ``Box`` bounds to the ``[-1, 1]`` the reward
    was trained on. The env's own reward stays in ``info["env_reward"]``. ``device`` is where
    r_hat runs (``cpu`` default).
    """

    def __init__(self, env: gym.Env, run_dir: str | Path | LearnedRewardFunction, device: str = "cpu") -> None:
        super().__init__(env)
        self.reward_fn = run_dir if isinstance(run_dir, LearnedRewardFunction) else load_reward(run_dir, device=device)
        reedrl_env = hasattr(env.unwrapped, "task_name") or hasattr(env, "task_name")
        space = env.observation_space
        if reedrl_env or isinstance(space, gym.spaces.Box):
            self._flatten = lambda obs: np.asarray(obs, dtype=np.float32).ravel()
            obs_dim = int(np.prod(space.shape))
        else:
            self._flatten = lambda obs: np.asarray(gym.spaces.flatten(space, obs), dtype=np.float32)
            obs_dim = int(np.prod(gym.spaces.flatten_space(space).shape))
        action = env.action_space
        if not isinstance(action, gym.spaces.Box):
            raise ConfigError(f"LearnedReward: the env's action space {action} is not a Box; the reward scores continuous actions")
        self._normalise = (lambda a: a) if reedrl_env else action_normaliser(action.low, action.high)
        dims = (obs_dim, int(np.prod(action.shape)))
        if dims != (self.reward_fn.obs_dim, self.reward_fn.act_dim):
            raise ConfigError(
                f"LearnedReward: the env has (obs, action) sizes {dims}, the reward of {self.reward_fn.task} takes "
                f"{(self.reward_fn.obs_dim, self.reward_fn.act_dim)}"
            )
        spec_id = getattr(env.spec, "id", None)
        task = self.reward_fn.task
        if spec_id and task.startswith("gym/") and task.removeprefix("gym/") != spec_id:
            warnings.warn(RunWarning(f"LearnedReward: the reward was learned on {task}, the env is {spec_id}"), stacklevel=2)
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = self._flatten(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._obs is None:
            raise RuntimeError("LearnedReward: call reset() before step()")
        scored = np.asarray(self._normalise(np.asarray(action, dtype=np.float64)), dtype=np.float32).ravel()
        reward = self.reward_fn(self._obs, scored)
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        info = {**info, "env_reward": env_reward}
        self._obs = self._flatten(obs)
        return obs, float(reward), terminated, truncated, info
