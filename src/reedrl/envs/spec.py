"""What every suite module hands the registry, and the argument checks they share.

A suite (``dmc``, ``metaworld``) is one module that lists its tasks as :class:`TaskEntry`
rows; the registry only merges those rows. Adding a suite = one module + one registry line.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np

from reedrl.errors import ConfigError

SuiteName = Literal["dmc", "metaworld", "toy", "gym", "factory"]

# dm_control seeds its tasks with a legacy ``np.random.RandomState``, which takes 32-bit seeds;
# ``reedrl.utils.rng.derive_seed`` produces exactly that range.
MAX_SEED = 2**32 - 1


@dataclass(frozen=True)
class TaskEntry:
    """One task of one suite, as the registry sees it."""

    name: str
    """Canonical name, ``"<suite>/<task>"`` (e.g. ``"dmc/walker-walk"``)."""
    suite: SuiteName
    """The suite the task belongs to."""
    aliases: tuple[str, ...]
    """Other accepted spellings; the registry matches them case- and ``_``/``-``-insensitively."""
    build: Callable[[int, int | None], gym.Env]
    """``build(seed, episode_length)`` -> a fresh env (``episode_length=None``: suite default)."""


def check_seed(seed: object, field: str = "seed") -> int:
    """Return ``seed`` as an int in ``[0, 2**32)``; raise :class:`ConfigError` naming ``field``."""
    # bool is an int subclass, but ``seed=True`` is always a mistake.
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError(f"{field} must be an int in [0, {MAX_SEED}], got {seed!r}")
    if not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"{field} must be in [0, {MAX_SEED}], got {seed}")
    return int(seed)


def check_episode_length(episode_length: object, default: int) -> int:
    """Return the time limit: ``default`` for ``None``, else a positive int (or ConfigError)."""
    if episode_length is None:
        return default
    if (
        isinstance(episode_length, bool)
        or not isinstance(episode_length, int)
        or episode_length < 1
    ):
        raise ConfigError(f"episode_length must be a positive int or None, got {episode_length!r}")
    return int(episode_length)


# Action bounds wider than this are "unbounded" (DMC's lqr declares +-1e10): rescaling [-1, 1]
# onto them would be meaningless, so such actions pass through unscaled.
UNBOUNDED_ACTION = 1e6


def action_rescaler(low: np.ndarray, high: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Map an action in [-1, 1] affinely onto ``[low, high]`` (identity where that is a no-op)."""
    low = np.broadcast_to(np.asarray(low, np.float64), np.shape(high)).copy()
    high = np.asarray(high, np.float64).copy()
    if np.all(low == -1.0) and np.all(high == 1.0):
        return _identity
    if (
        not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)))
        or np.max(np.abs([low, high])) > UNBOUNDED_ACTION
    ):
        return _identity
    center, half_width = (high + low) / 2.0, (high - low) / 2.0
    return lambda action: center + half_width * action


def _identity(action: np.ndarray) -> np.ndarray:
    return action


def action_normaliser(low: np.ndarray, high: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """The inverse of :func:`action_rescaler`: an action in ``[low, high]`` -> ``[-1, 1]``."""
    low = np.broadcast_to(np.asarray(low, np.float64), np.shape(high)).copy()
    high = np.asarray(high, np.float64).copy()
    if action_rescaler(low, high) is _identity:
        return _identity
    center, half_width = (high + low) / 2.0, (high - low) / 2.0
    return lambda action: (action - center) / half_width
