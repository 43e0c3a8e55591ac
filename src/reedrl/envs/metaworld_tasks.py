"""Meta-World (metaworld 3.1.1) MT1 tasks as gymnasium envs with float32 state observations.

metaworld 3 ships the v2 task set under ``*-v3`` names. Each env holds one MT1 *train task*
(a goal configuration): ``metaworld.MT1(name, seed=seed)`` generates the benchmark's 50 train
tasks and the construction seed picks one, kept for the env's life (the goal is part of the
39-dim observation, as in MT1). With the goal fixed, resets are deterministic: a reset seed
changes nothing in the state. ``goal_per_episode=True`` instead draws a new goal from the
task's goal space at every reset from the env's own seeded stream (B-Pref's reference code
unfreezes the goal this way, ``env._freeze_rand_vec = False``, but with the global RNG).

Because the goal comes from the construction seed, an evaluation env must be built with the
same seed as the training env (and fed different reset seeds) to face the same goal.

Episode length is the package's ``max_path_length`` (500); ``info["success"]`` is 0.0/1.0 at
every step. metaworld is imported on first use; nothing here renders.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

from reedrl.envs.spec import TaskEntry, check_episode_length, check_seed
from reedrl.errors import UnknownNameError
from reedrl.utils.rng import numpy_generator

SUITE = "metaworld"
_VERSION_SUFFIX = "-v3"


@functools.cache
def _metaworld() -> Any:
    import metaworld

    return metaworld


def task_entries() -> list[TaskEntry]:
    """One :class:`TaskEntry` per MT1 task, named ``metaworld/<task>-v3``."""
    entries = []
    for env_name in _metaworld().MT1.ENV_NAMES:
        base = env_name.removesuffix(_VERSION_SUFFIX)
        entries.append(
            TaskEntry(
                name=f"{SUITE}/{env_name}",
                suite=SUITE,
                # "button-press", "button-press-v3", "metaworld/button-press", and B-Pref's
                # "metaworld_button-press-v2" (metaworld 3 renamed the v2 set to v3).
                aliases=(env_name, base, f"{SUITE}/{base}", f"{SUITE}_{base}-v2", f"{base}-v2"),
                build=functools.partial(_build, env_name),
            )
        )
    return entries


def _build(env_name: str, seed: int, episode_length: int | None) -> MetaWorldEnv:
    # One fixed MT1 train task per env (seeded). B-Pref's code redraws the goal at every reset;
    # that mode (goal_per_episode=True) is available but not the default: see the README.
    return make_metaworld_env(env_name, seed=seed, episode_length=episode_length)


@functools.lru_cache(maxsize=16)
def _mt1_train_tasks(env_name: str, seed: int) -> tuple[Any, ...]:
    """The 50 MT1 train tasks of ``env_name`` for ``seed`` (cached: a training env and its
    evaluation env share them, and generating them resets a fresh env 50 times).

    ``MT1`` seeds the global numpy RNG while it samples goals and restores it afterwards,
    so the global stream is left as it was and the tasks depend on ``seed`` only.
    """
    return tuple(_metaworld().MT1(env_name, seed=seed).train_tasks)


def make_metaworld_env(
    env_name: str, seed: int, episode_length: int | None = None, goal_per_episode: bool = False
) -> MetaWorldEnv:
    """Build MT1 task ``env_name`` (e.g. ``"button-press-v3"``) with the train task picked by ``seed``.

    ``goal_per_episode=True`` redraws the goal at every reset from the env's stream (seeded
    by ``seed``, reseeded by ``reset(seed=s)``) instead of keeping the MT1 train task's goal.
    """
    seed = check_seed(seed)
    metaworld = _metaworld()
    if env_name not in metaworld.MT1.ENV_NAMES:
        raise UnknownNameError("metaworld task", env_name, metaworld.MT1.ENV_NAMES)
    tasks = _mt1_train_tasks(env_name, seed)
    # A stream of its own, so the task index is independent of anything else seeded by `seed`.
    task = tasks[int(numpy_generator(seed, "metaworld-task").integers(len(tasks)))]
    sawyer = metaworld.env_dict.ALL_V3_ENVIRONMENTS[env_name]()
    sawyer.set_task(task)
    return MetaWorldEnv(sawyer, env_name, seed, episode_length, goal_per_episode)


class MetaWorldEnv(gym.Wrapper[np.ndarray, np.ndarray, np.ndarray, np.ndarray]):
    """One Meta-World task. Observation ``(39,)`` float32 (goal last), action ``(4,)`` in [-1, 1].

    The goal is fixed for the env's life unless ``goal_per_episode``. ``env.unwrapped`` is the
    metaworld ``SawyerXYZEnv`` (its ``set_task`` has been called).
    """

    suite: str = SUITE

    def __init__(
        self,
        sawyer: Any,
        env_name: str,
        seed: int,
        episode_length: int | None,
        goal_per_episode: bool,
    ) -> None:
        super().__init__(sawyer)
        self.task_name = f"{SUITE}/{env_name}"
        self.episode_length = check_episode_length(episode_length, int(sawyer.max_path_length))
        self.goal_per_episode = goal_per_episode
        # metaworld raises once its own step counter passes max_path_length; an instance
        # attribute (shadowing the class default 500) lets a longer override run.
        sawyer.max_path_length = self.episode_length
        if goal_per_episode:
            # Draw each reset's goal from the env's own np_random instead of the frozen one.
            sawyer._freeze_rand_vec = False
            sawyer.seeded_rand_vec = True
        sawyer.np_random, _ = seeding.np_random(seed)

        # Bounds of the goal-observable space (set_task recomputed them), as float32: the
        # env clips observations to these bounds, and rounding keeps them inside.
        space = sawyer.sawyer_observation_space
        self.observation_space = gym.spaces.Box(
            space.low.astype(np.float32), space.high.astype(np.float32), dtype=np.float32
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32, seed=seed)
        self._steps = 0
        self._needs_reset = True

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``seed`` reseeds the env's stream (only goals use it)."""
        sawyer = self.env
        if seed is not None:
            seed = check_seed(seed, "reset seed")
            # metaworld's own reset ignores its seed argument.
            sawyer.np_random, _ = seeding.np_random(seed)
        obs, info = sawyer.reset()
        self._steps = 0
        self._needs_reset = False
        return obs.astype(np.float32), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one action ``(4,)`` (xyz delta, gripper); return the ground-truth task reward."""
        if self._needs_reset:
            raise RuntimeError(
                f"{self.task_name}: call reset() before step() (episode over or not started)"
            )
        obs, reward, _, _, info = self.env.step(action)
        self._steps += 1
        info["success"] = float(info["success"])
        truncated = self._steps >= self.episode_length
        self._needs_reset = truncated
        return obs.astype(np.float32), float(reward), False, truncated, info
