"""Your own environment: any gymnasium id (``gym/<id>``) or factory (``module:callable``).

``gym/HalfCheetah-v5`` builds ``gymnasium.make("HalfCheetah-v5")``; a bare registered id
(``Pendulum-v1``) and ``gymnasium/<id>`` mean the same. ``mypkg.envs:make_env`` calls
``make_env(**env_kwargs)`` (adding ``seed=`` when the callable takes one), which must return a
``gymnasium.Env``; its canonical name is ``factory/mypkg.envs:make_env``. Either way the env
is adapted to what every reedrl env is (:class:`GymTask`):

- a flat float32 observation (a ``Box`` of any shape is flattened, ``Dict``/``Tuple`` spaces of
  boxes through ``gymnasium.spaces.flatten``);
- a continuous action in ``[-1, 1]`` rescaled affinely onto the env's ``Box`` bounds, as for
  DMC (a discrete action space is refused: SAC and PPO here act in continuous spaces);
- the time limit from the env's own (``spec.max_episode_steps``, a gymnasium registration's
  or a ``TimeLimit`` wrapper's), else :data:`GENERIC_EPISODE_LENGTH`; ``episode_length``
  overrides it; ``terminated`` passes through unchanged;
- ``seed`` seeds the first reset and the action space; every later reset is seeded by the
  loops, so runs are deterministic when the env is.

These suites get the generic presets (``reedrl.runs.presets.GENERIC_PRESET_SUITE``).
"""

from __future__ import annotations

import difflib
import importlib
import inspect
import re
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from reedrl.envs.spec import action_rescaler, check_episode_length, check_seed
from reedrl.errors import ConfigError

GYM_SUITE = "gym"
FACTORY_SUITE = "factory"
GYM_PREFIXES = ("gym/", "gymnasium/")
GENERIC_EPISODE_LENGTH = 1000
"""Time limit of an env that states none: DMC's 1000 steps (B-Pref, SPEC.md)."""

_FACTORY = re.compile(r"^[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*$")


def is_factory_name(name: str) -> bool:
    """``"mypkg.envs:make_env"`` (or ``"factory/mypkg.envs:make_env"``) names a factory."""
    return bool(_FACTORY.match(name.removeprefix(f"{FACTORY_SUITE}/")))


def canonical_gym_name(name: str) -> str | None:
    """``gym/<id>``, ``gymnasium/<id>`` or a registered id -> ``gym/<id>``; a factory name ->
    ``factory/<module:attr>`` (imported to check it exists); None when ``name`` is neither."""
    if is_factory_name(name):
        target = name.removeprefix(f"{FACTORY_SUITE}/")
        resolve_factory(target)
        return f"{FACTORY_SUITE}/{target}"
    for prefix in GYM_PREFIXES:
        if name.startswith(prefix):
            env_id = name.removeprefix(prefix)
            if env_id not in gym.registry:
                close = difflib.get_close_matches(env_id, list(gym.registry), n=5, cutoff=0.6)
                hint = f"; did you mean {', '.join(close)}?" if close else ""
                raise ConfigError(
                    f"task {name!r}: {env_id!r} is not a registered gymnasium id{hint} "
                    "(import the package that registers it, or give a factory module:callable)"
                )
            return f"{GYM_SUITE}/{env_id}"
    if name in gym.registry:
        return f"{GYM_SUITE}/{name}"
    return None


def resolve_factory(target: str) -> Callable[..., Any]:
    """The callable ``module:attr`` names; a one-line ConfigError when it cannot be imported."""
    module_name, _, attr = target.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as exc:
        raise ConfigError(f"task {target!r}: cannot import {module_name!r} ({exc})") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"task {target!r}: module {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ConfigError(f"task {target!r}: {attr!r} is not callable (a factory returns a gymnasium.Env)")
    return obj


def build(
    canonical: str,
    seed: int,
    episode_length: int | None,
    env_kwargs: Mapping[str, Any] | None = None,
    factory: Callable[..., Any] | None = None,
) -> GymTask:
    """The env of a ``gym/`` or ``factory/`` task, or of a task registered with its ``factory``
    (``reedrl.register("task", "mylab/reach", make_env)``); see the module docstring."""
    suite, _, target = canonical.partition("/")
    kwargs = dict(env_kwargs or {})
    if suite == GYM_SUITE and factory is None:
        if episode_length is not None:
            kwargs["max_episode_steps"] = check_episode_length(episode_length, GENERIC_EPISODE_LENGTH)
        try:
            env = gym.make(target, **kwargs)
        except TypeError as exc:  # an env_kwargs key the env does not take
            raise ConfigError(f"env_kwargs for {canonical}: {exc}") from None
    else:
        factory = factory or resolve_factory(target)
        if _takes_seed(factory) and "seed" not in kwargs:
            kwargs["seed"] = seed
        try:
            env = factory(**kwargs)
        except TypeError as exc:
            raise ConfigError(f"task {canonical}: calling the factory failed ({exc}); its arguments come from env_kwargs") from None
        if not isinstance(env, gym.Env):
            raise ConfigError(f"task {canonical}: the factory returned {type(env).__name__}, not a gymnasium.Env")
    return GymTask(env, canonical, suite, seed, episode_length)


def _takes_seed(factory: Callable[..., Any]) -> bool:
    try:
        parameters = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return False
    return "seed" in parameters


def _time_limit(env: gym.Env) -> int | None:
    """The env's own limit: its spec's ``max_episode_steps`` or a ``TimeLimit`` wrapper's."""
    spec = getattr(env, "spec", None)
    if spec is not None and spec.max_episode_steps:
        return int(spec.max_episode_steps)
    while isinstance(env, gym.Wrapper):
        if isinstance(env, gym.wrappers.TimeLimit):
            return int(env._max_episode_steps)
        env = env.env
    return None


class GymTask(gym.Wrapper):
    """A gymnasium env as a reedrl task: flat float32 obs, actions in [-1, 1], a time limit.

    Exposes ``task_name`` (canonical), ``suite`` and ``episode_length`` like the DMC and
    Meta-World envs; ``step`` returns the env's own reward.
    """

    def __init__(self, env: gym.Env, name: str, suite: str, seed: int, episode_length: int | None) -> None:
        super().__init__(env)
        seed = check_seed(seed)
        self.task_name, self.suite = name, suite
        self.episode_length = check_episode_length(episode_length, _time_limit(env) or GENERIC_EPISODE_LENGTH)
        space = env.observation_space
        if isinstance(space, gym.spaces.Box):
            self._flatten: Callable[[Any], np.ndarray] = lambda obs: np.asarray(obs, dtype=np.float32).ravel()
            obs_dim = int(np.prod(space.shape))
        else:
            try:
                flat = gym.spaces.flatten_space(space)
            except NotImplementedError:
                raise ConfigError(f"task {name}: observation space {space} cannot be flattened to a vector") from None
            self._flatten = lambda obs: np.asarray(gym.spaces.flatten(space, obs), dtype=np.float32)
            obs_dim = int(np.prod(flat.shape))
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        action = env.action_space
        if not isinstance(action, gym.spaces.Box) or len(action.shape) != 1:
            raise ConfigError(
                f"task {name}: action space {action} is not a 1-D Box; reedrl's SAC and PPO act in continuous spaces"
            )
        self._action_shape = action.shape
        self.action_space = gym.spaces.Box(-1.0, 1.0, action.shape, np.float32, seed=seed)
        self._to_env_action = action_rescaler(action.low, action.high)
        self._first_seed: int | None = seed
        self._steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; an unseeded first reset uses the construction seed."""
        if seed is None:
            seed = self._first_seed
        self._first_seed = None
        self._steps = 0
        obs, info = self.env.reset(seed=seed, options=options)
        return self._flatten(obs), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one action ``(act_dim,)`` in [-1, 1]; return the env's reward."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self._action_shape:
            raise ValueError(f"{self.task_name}: action shape {action.shape} != {self._action_shape}")
        obs, reward, terminated, truncated, info = self.env.step(self._to_env_action(action).astype(self.env.action_space.dtype))
        self._steps += 1
        truncated = bool(truncated or self._steps >= self.episode_length) and not terminated
        return self._flatten(obs), float(reward), bool(terminated), truncated, info
