"""The method registry: every algorithm, auxiliary task, bonus, reward trainer, reward network,
query sampler, teacher and named task, declared once.

Each :class:`Method` has a name, a one-line description, a citation, the config section it
reads, the loops (``algo`` values) and reward observations it combines with, and its builder.
The CLI's choices and help, the config's combination checks, the sweep spec's method values
and the report's method names all read it. reedrl's own methods are declared in
:mod:`reedrl.registry.builtin`.

Third-party code extends it without editing reedrl, in either of two ways:

- call :func:`register` (``reedrl.register``) before training, e.g. from your own script;
- declare an entry point in the group ``reedrl.plugins`` (pyproject.toml:
  ``[project.entry-points."reedrl.plugins"] mine = "mypkg.reedrl_plugin:register"``): the
  object it names is loaded the first time the registry is read (a callable is called with no
  argument; a module is imported), so ``reedrl train --sampler mine`` finds it.

Builders by kind (what the run calls; keyword arguments):

- ``sampler``: ``build(candidate_multiplier=int) -> QuerySampler``;
- ``reward_trainer``: ``build(ensemble, config, rng, surf=, segment_length=, recent_episodes=)``
  ``-> RewardTrainer`` (``reedrl.algorithms.hooks.RewardTrainer``);
- ``teacher``: ``build(segment_length=, episode_length=, seed=, **teacher_overrides) -> Teacher``
  (``reedrl.teachers.base.Teacher``: ``name``, ``costly``, ``asks_person``, ``label``, ``state_dict``);
- ``aux``: ``build(reward_model, generator, config) -> LoopHook`` (``reedrl.algorithms.hooks.LoopHook``;
  ``config`` is the run config's ``section`` or None, ``generator`` a seeded ``torch.Generator``);
- ``bonus``: ``build(config) -> bonus`` with ``score(reward_model, obs, actions) -> (r_hat, bonus)``
  and ``weight(step) -> float`` (``reedrl.rewards.rune.RuneBonus``; ``config`` as for ``aux``);
- ``task``: ``build(**env_kwargs) -> gymnasium.Env`` (adapted as a factory task,
  :mod:`reedrl.envs.gym_tasks`; ``seed=`` is added when the callable takes it).
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from reedrl.errors import ConfigError, UnknownNameError

PLUGIN_GROUP = "reedrl.plugins"
"""The entry point group whose objects are loaded the first time the registry is read."""

KINDS: dict[str, str] = {
    "algo": "algo",
    "aux": "aux",
    "bonus": "bonus",
    "reward_trainer": "reward_trainer",
    "reward_network": "reward.network",
    "sampler": "sampler",
    "teacher": "teacher",
    "task": "task",
}
"""Kinds of registered methods -> the config field they are named in (and messages use)."""

PREFERENCE_LOOPS = ("pebble", "prefppo")
OBSERVATIONS = ("state", "pixels")


@dataclass(frozen=True)
class Method:
    """One registered method of one kind."""

    kind: str
    """One of :data:`KINDS`."""
    name: str
    """Its value in the config and on the command line (``--sampler NAME``)."""
    description: str
    """One line, shown in ``--help``."""
    citation: str = ""
    """Where it comes from (paper, table, reference code); empty for reedrl's own."""
    build: Callable[..., Any] | None = None
    """Its builder (see the module docstring for each kind's arguments); None where the run
    builds it itself (algorithms, ``none``)."""
    section: str | None = None
    """The config section it reads (``surf``, ``mrn``, ``reed``, ``rune``), if any."""
    loops: tuple[str, ...] = PREFERENCE_LOOPS
    """The ``algo`` values it combines with."""
    loops_reason: str = ""
    """Why it needs those loops (the error names it)."""
    observations: tuple[str, ...] = OBSERVATIONS
    """The ``reward.obs`` values it combines with."""
    observations_reason: str = ""
    """Why it needs those observations (the error names it)."""
    report_name: str = ""
    """Its part in a run's derived method name in reports (empty: adds nothing)."""
    prefppo_report_name: str = ""
    """Its part in a PrefPPO run's derived method name, where the paper's PrefPPO tables name
    it differently (empty: ``report_name``)."""
    source: str = "reedrl"
    """Who registered it: ``reedrl``, an entry point's name, or ``register``."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Kind-specific facts (e.g. an aux's SSL task and objective)."""

    def check_loop(self, algo: str, subject: str) -> None:
        """ConfigError starting with ``subject`` (``"bonus=rune"``) when this method cannot run
        with ``algo``."""
        if algo not in self.loops:
            why = f": {self.loops_reason}" if self.loops_reason else ""
            raise ConfigError(f"{subject} needs --algo {' or '.join(self.loops)}{why}, got --algo {algo}")

    def check_observations(self, obs: str, subject: str) -> None:
        """ConfigError starting with ``subject`` when this method cannot run with ``reward.obs=obs``."""
        if obs not in self.observations:
            why = f": {self.observations_reason}" if self.observations_reason else ""
            if obs == OBSERVATIONS[0]:  # the default: say what to add
                raise ConfigError(f"{subject} needs --reward-obs {' or '.join(self.observations)}{why}, got reward.obs={obs}")
            raise ConfigError(f"{subject} cannot take --reward-obs {obs}{why}")


_METHODS: dict[str, dict[str, Method]] = {kind: {} for kind in KINDS}
_state: dict[str, Any] = {"builtin": False, "plugins": False, "loading": False, "current_source": None}


def register(
    kind: str,
    name: str,
    build: Callable[..., Any] | None = None,
    *,
    description: str,
    replace: bool = False,
    **facts: Any,
) -> Method:
    """Declare method ``name`` of ``kind`` (see :class:`Method` for ``facts``); returns it.

    A name already registered is refused unless ``replace=True`` (a plugin shadowing a
    built-in method silently would change what a config means).
    """
    if kind not in KINDS:
        raise ConfigError(f"register: unknown kind {kind!r}; valid kinds: {', '.join(KINDS)}")
    if not name or any(c.isspace() for c in name) or "=" in name:
        raise ConfigError(f"register: {KINDS[kind]} name {name!r} must be non-empty, without spaces or '='")
    if kind == "task" and (name.count("/") != 1 or name.startswith("/") or name.endswith("/")):
        raise ConfigError(f"register: a task is named SUITE/NAME (e.g. mylab/reach), got {name!r}")
    if kind == "task" and build is None:
        raise ConfigError(f"register: task {name!r} needs a build callable returning a gymnasium.Env")
    _ensure_builtin()
    table = _METHODS[kind]
    if name in table and not replace:
        raise ConfigError(f"register: {KINDS[kind]} {name!r} is already registered (by {table[name].source}); "
                          "pass replace=True to replace it")
    if "source" not in facts:
        facts["source"] = _state.get("current_source") or "register"
    method = Method(kind=kind, name=name, description=description, build=build, **facts)
    table[name] = method
    return method


def methods(kind: str) -> dict[str, Method]:
    """Name -> method of ``kind``, built-ins first, then plugins in registration order."""
    if kind not in KINDS:
        raise ConfigError(f"unknown kind {kind!r}; valid kinds: {', '.join(KINDS)}")
    _ensure_builtin()
    load_plugins()
    return dict(_METHODS[kind])


def names(kind: str) -> tuple[str, ...]:
    """The registered names of ``kind``."""
    return tuple(methods(kind))


def get(kind: str, name: str) -> Method:
    """Method ``name`` of ``kind``; :class:`UnknownNameError` listing the valid names."""
    table = methods(kind)
    if name not in table:
        raise UnknownNameError(KINDS[kind], name, table)
    return table[name]


def lazy(module: str, attribute: str) -> Callable[..., Any]:
    """A builder that imports ``module.attribute`` only when called (the CLI's help and the
    config checks then need no torch model code)."""

    def build(*args: Any, **kwargs: Any) -> Any:
        return getattr(importlib.import_module(module), attribute)(*args, **kwargs)

    build.__qualname__ = build.__name__ = f"lazy({module}:{attribute})"
    return build


def load_plugins() -> None:
    """Load every ``reedrl.plugins`` entry point once; a broken plugin is a warning, not a
    crash of reedrl (its methods are then unknown names, which say what is registered)."""
    if _state["plugins"] or _state["loading"]:
        return
    _state["loading"] = True
    try:
        from importlib.metadata import entry_points

        for point in entry_points(group=PLUGIN_GROUP):
            _state["current_source"] = f"plugin {point.name} ({point.value})"
            try:
                loaded = point.load()
                if callable(loaded):
                    loaded()
            except Exception as exc:  # noqa: BLE001 - any failure of third-party code
                warnings.warn(f"reedrl plugin {point.name} ({point.value}) failed to load: {type(exc).__name__}: {exc}",
                              RuntimeWarning, stacklevel=2)
            finally:
                _state["current_source"] = None
        _state["plugins"] = True
    finally:
        _state["loading"] = False


def _ensure_builtin() -> None:
    if not _state["builtin"]:
        _state["builtin"] = True
        _state["current_source"] = "reedrl"
        try:
            importlib.import_module("reedrl.registry.builtin")
        finally:
            _state["current_source"] = None


def help_text(kind: str, lead: str = "") -> str:
    """``--help`` text of a flag choosing a ``kind``: each name with its description."""
    choices = "; ".join(f"{m.name}: {m.description}" for m in methods(kind).values())
    return f"{lead}{choices}" if lead else choices


__all__ = ["KINDS", "PLUGIN_GROUP", "Method", "get", "help_text", "lazy", "load_plugins", "methods", "names", "register"]
