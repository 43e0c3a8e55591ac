"""Task names -> envs, across suites.

Canonical names are ``"<suite>/<task>"``: ``dmc/<domain>-<task>`` for every
``dm_control.suite`` task and ``metaworld/<task>-v3`` for every MT1 task. Lookup also accepts
each suite's aliases (``walker-walk``, ``button-press``, B-Pref's ``walker_walk`` and
``metaworld_button-press-v2``), case-insensitively and with ``_`` and ``-`` interchangeable.
A suite's package is imported only when one of its names is first needed.

Beyond the listed suites, any gymnasium id (``gym/Hopper-v5``, or the bare registered id) and
any factory (``mypkg.envs:make_env``) is a task: :mod:`reedrl.envs.gym_tasks`.
"""

from __future__ import annotations

import difflib
import functools
from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym

from reedrl import registry
from reedrl.envs import dmc, gym_tasks, metaworld_tasks, toy
from reedrl.envs.spec import TaskEntry, check_seed
from reedrl.errors import ConfigError, UnknownNameError

# Suite name -> its task list. A new suite is one module and one line here.
_SUITES: dict[str, Callable[[], list[TaskEntry]]] = {
    dmc.SUITE: dmc.task_entries,
    metaworld_tasks.SUITE: metaworld_tasks.task_entries,
    toy.SUITE: toy.task_entries,
}


def make_env(
    name: str, seed: int, episode_length: int | None = None, env_kwargs: Mapping[str, Any] | None = None
) -> gym.Env:
    """Build task ``name`` (canonical or alias) seeded with ``seed`` in ``[0, 2**32)``.

    ``episode_length`` overrides the suite's time limit (1000 DMC, 500 Meta-World), e.g. for
    short demos and tests. The env exposes ``task_name`` (canonical), ``suite`` and
    ``episode_length``; ``step`` returns the ground-truth reward, and
    ``reset(seed=s)`` + the same actions reproduce observations and rewards bit for bit.

    ``seed`` fixes what an env *is* (a Meta-World env's goal; DMC's stream until the first
    seeded reset); reset seeds fix each episode. An evaluation env for a Meta-World run must
    therefore be built with the training env's ``seed`` to face the same goal.

    ``env_kwargs`` go to ``gymnasium.make`` or the factory of a ``gym/`` or factory task.
    """
    canonical = canonical_task_name(name)
    seed = check_seed(seed)
    suite = canonical.partition("/")[0]
    registered = registry.methods("task").get(canonical)
    if registered is not None:
        return gym_tasks.build(canonical, seed, episode_length, env_kwargs, factory=registered.build)
    if suite in (gym_tasks.GYM_SUITE, gym_tasks.FACTORY_SUITE):
        return gym_tasks.build(canonical, seed, episode_length, env_kwargs)
    if env_kwargs:
        raise ConfigError(f"env_kwargs: {canonical}'s suite takes none (they are for gym/ and module:callable tasks)")
    return _entries(suite)[canonical].build(seed, episode_length)


def canonical_task_name(name: str) -> str:
    """``"button-press"`` -> ``"metaworld/button-press-v3"``, ``"Hopper-v5"`` -> ``"gym/Hopper-v5"``,
    ``"mypkg.envs:make_env"`` -> ``"factory/mypkg.envs:make_env"``; unknown names raise
    UnknownNameError."""
    if not isinstance(name, str):
        raise ConfigError(f"task must be a string, got {type(name).__name__} {name!r}")
    # A canonical name needs only its own suite loaded.
    suite, slash, _ = name.partition("/")
    if slash and suite in _SUITES and name in _entries(suite):
        return name
    if name in registry.methods("task"):  # reedrl.register("task", "mylab/reach", make_env)
        return name
    if gym_tasks.is_factory_name(name) or (slash and name.startswith(gym_tasks.GYM_PREFIXES)):
        canonical = gym_tasks.canonical_gym_name(name)
        assert canonical is not None
        return canonical
    aliases, ambiguous = _alias_table()
    key = _normalise(name)
    if key in aliases:
        return aliases[key]
    if key in ambiguous:
        raise UnknownNameError("task", name, ambiguous[key])
    registered = gym_tasks.canonical_gym_name(name)  # a bare gymnasium id: Pendulum-v1
    if registered is not None:
        return registered
    raise _unknown_task(name, key, aliases)


def list_tasks() -> list[str]:
    """Every listed task's canonical name (the suites' and ``reedrl.register``-ed ones), sorted."""
    return sorted([*(name for suite in _SUITES for name in _entries(suite)), *registry.names("task")])


@functools.cache
def _entries(suite: str) -> dict[str, TaskEntry]:
    """Canonical name -> entry for one suite (imports that suite's package once)."""
    return {entry.name: entry for entry in _SUITES[suite]()}


def _normalise(name: str) -> str:
    return name.strip().lower().replace("_", "-")


@functools.cache
def _alias_table() -> tuple[dict[str, str], dict[str, list[str]]]:
    """(normalised alias -> canonical name, normalised alias -> its candidates if ambiguous)."""
    candidates: dict[str, set[str]] = {}
    for suite in _SUITES:
        for entry in _entries(suite).values():
            for alias in (entry.name, *entry.aliases):
                candidates.setdefault(_normalise(alias), set()).add(entry.name)
    # An alias two tasks share (none today) names neither; the canonical names still work.
    aliases = {key: next(iter(names)) for key, names in candidates.items() if len(names) == 1}
    ambiguous = {key: sorted(names) for key, names in candidates.items() if len(names) > 1}
    return aliases, ambiguous


def _unknown_task(name: str, key: str, aliases: dict[str, str]) -> UnknownNameError:
    """UnknownNameError listing every canonical name, with close matches named first."""
    error = UnknownNameError("task", name, list_tasks())
    error.args = (f"{error.args[0]}; also gym/<gymnasium id> or a factory module:callable",)
    close = difflib.get_close_matches(key, aliases, n=5, cutoff=0.6)
    suggestions = list(dict.fromkeys(aliases[match] for match in close))  # dedupe, keep rank
    if suggestions:
        # The full list runs to ~100 names: put the likely intended ones first, same line.
        error.args = (
            f"unknown task {name!r}; did you mean {', '.join(suggestions)}? "
            f"valid choices: {', '.join(error.valid)}; also gym/<gymnasium id> or a factory module:callable",
        )
    return error
