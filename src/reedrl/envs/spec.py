"""What every suite module hands the registry, and the argument checks they share.

A suite (``dmc``, ``metaworld``) is one module that lists its tasks as :class:`TaskEntry`
rows; the registry only merges those rows. Adding a suite = one module + one registry line.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym

from reedrl.errors import ConfigError

SuiteName = Literal["dmc", "metaworld", "toy"]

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
