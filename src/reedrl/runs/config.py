"""The resolved configuration of one run, and dotted-key overrides (``sac.actor_lr=1e-3``)."""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import json
import textwrap
import types
import typing
from dataclasses import dataclass, field
from typing import Any

import yaml

from reedrl import registry
from reedrl.agents import SACConfig
from reedrl.agents.ppo import PPOConfig
from reedrl.agents.state_entropy import StateEntropyConfig
from reedrl.algorithms.config import PebbleConfig, PrefPPOConfig
from reedrl.algorithms.mrn import MRNConfig
from reedrl.envs.pixels import PixelConfig
from reedrl.errors import ConfigError
from reedrl.human.config import HumanConfig
from reedrl.reed.config import REEDConfig
from reedrl.rewards import RewardModelConfig
from reedrl.rewards.rune import RuneConfig
from reedrl.rewards.surf import SURFConfig

PREFERENCE_ALGORITHMS = registry.PREFERENCE_LOOPS
"""The algorithms that learn their reward from preferences (``pebble``, ``prefppo``)."""
# The algorithms, auxiliary tasks, bonuses, reward trainers and networks a config may name are
# those of the method registry (reedrl.registry; reedrl's own in reedrl.registry.builtin).


def _registered(kind: str, name: str) -> registry.Method:
    """The registered method ``name`` of ``kind``, or a ConfigError listing the valid names."""
    table = registry.methods(kind)
    if name not in table:
        raise ConfigError(f"unknown {registry.KINDS[kind]} {name!r}; valid choices: {', '.join(table)}")
    return table[name]


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a run. Saved as ``config.json`` in the run directory."""

    task: str
    """Canonical task name, e.g. ``dmc/walker-walk`` or ``metaworld/button-press-v3``."""
    algo: str = "pebble"
    """``sac`` / ``ppo`` (ground-truth reward) or ``pebble`` / ``prefppo`` (preference-learned reward)."""
    seed: int = 0
    """The run seed; every component's random stream is derived from it."""
    steps: int = 500_000
    """Environment steps (paper Table 3: 500k, 1M quadruped and sweep-into)."""
    device: str = "auto"
    """``auto`` (CUDA when present), ``cpu`` or ``cuda[:N]``."""
    episode_length: int | None = None
    """Override of the task's time limit (None: the suite's, 1000 DMC / 500 MetaWorld; a
    gymnasium env's own limit, else 1000)."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of ``gymnasium.make`` (``gym/<id>`` tasks) or of the factory
    (``module:callable`` tasks), e.g. ``--set env_kwargs.terminate_when_unhealthy=false``. The
    presets set ``terminate_when_unhealthy: false`` for gymnasium's MuJoCo locomotion tasks
    (``reedrl.runs.presets.GYM_TASK_PRESETS``); other suites take none."""
    eval_every: int = 10_000
    """Evaluate every this many steps (SPEC.md / B-Pref: 10k)."""
    eval_episodes: int = 10
    """Deterministic evaluation episodes per evaluation (SPEC.md / B-Pref: 10)."""
    checkpoint_every: int = 10_000
    """Checkpoint at the first episode end after this many steps since the last one."""
    replay_capacity: int | None = None
    """Replay buffer size (None: ``steps``, as B-Pref's ``replay_buffer_capacity``)."""
    threads: int | None = None
    """torch intra-op threads: >= 1, or 0 / None for torch's default (one per physical core)."""
    sac: SACConfig = field(default_factory=SACConfig)
    reward: RewardModelConfig = field(default_factory=RewardModelConfig)
    pebble: PebbleConfig = field(default_factory=PebbleConfig)
    """The preference schedule (budget, M, K, segments, teacher, sampler), PEBBLE's and
    PrefPPO's; the seed/unsupervised/reset fields are PEBBLE's."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """The PPO agent of ``algo=ppo|prefppo`` (the presets set Paper T3's PPO column)."""
    prefppo: PrefPPOConfig = field(default_factory=PrefPPOConfig)
    aux: str = "none"
    """Auxiliary task of the reward model: none, reed-distillation, reed-contrastive,
    image-aug-distillation, image-aug-contrastive (the last two with ``reward.obs=pixels``)."""
    reed: REEDConfig = field(default_factory=REEDConfig)
    bonus: str = "none"
    """Exploration bonus on the learned reward: none, or rune (RUNE: r_hat's ensemble std,
    weighted by a decaying beta_t; combines with any ``aux``)."""
    rune: RuneConfig = field(default_factory=RuneConfig)
    reward_trainer: str = "bt"
    """How the reward learns from preferences: bt (PEBBLE's Bradley-Terry training), surf (SURF:
    semi-supervised pseudo-labels on temporal crops, ``surf.*``) or mrn (MRN: Bradley-Terry plus a
    bilevel step through SAC's critic, ``mrn.*``; PEBBLE on states only). Combines with any
    ``aux`` and ``bonus``."""
    surf: SURFConfig = field(default_factory=SURFConfig)
    """SURF's settings (used with ``reward_trainer=surf``)."""
    mrn: MRNConfig = field(default_factory=MRNConfig)
    """MRN's settings (used with ``reward_trainer=mrn``)."""
    pixels: PixelConfig = field(default_factory=PixelConfig)
    """Rendering of the frames a pixel reward model sees (used with ``reward.obs=pixels``)."""
    human: HumanConfig = field(default_factory=HumanConfig)
    """The labelling server and waiting of ``pebble.teacher=human`` (ignored otherwise)."""
    reward_from: str | None = None
    """Reward reuse (paper App. H.2): a finished run directory whose final learned reward is
    frozen and trains this run's SAC from scratch (needs ``algo=sac``). None: ground truth."""
    label: str = ""
    """Method name in reports (sweeps set it from their ``methods``); empty: derived from
    ``algo``, ``aux``, ``bonus``, ``reward.network`` and ``reward_from``."""

    def __post_init__(self) -> None:
        self._check_methods()
        if self.reward_from is not None and self.algo != "sac":
            raise ConfigError(f"reward_from needs algo=sac (SAC trains on the frozen reward), got algo={self.algo}")
        if self.seed < 0:
            raise ConfigError(f"seed must be >= 0 (it seeds numpy's SeedSequence), got {self.seed}")
        if self.threads is not None and self.threads < 0:
            raise ConfigError(f"threads must be >= 1, or 0 for torch's default (one per core), got {self.threads}")
        for name in ("steps", "eval_every", "eval_episodes", "checkpoint_every"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name} must be positive, got {getattr(self, name)}")
        if self.replay_capacity is not None and self.replay_capacity <= 0:
            raise ConfigError(f"replay_capacity must be positive, got {self.replay_capacity}")
        if self.episode_length is not None and self.episode_length <= 0:
            raise ConfigError(f"episode_length must be positive, got {self.episode_length}")
        if self.algo in ("sac", "pebble") and self.pebble.num_seed_steps < 1:
            raise ConfigError(
                f"pebble.num_seed_steps must be >= 1 (the first SAC update samples a buffered transition), got {self.pebble.num_seed_steps}"
            )
        entropy_k = StateEntropyConfig().k
        if self.algo == "pebble" and self.pebble.num_unsup_steps > 0 and self.pebble.num_seed_steps < entropy_k + 1:
            raise ConfigError(
                f"pebble.num_seed_steps must be >= {entropy_k + 1} with pebble.num_unsup_steps > 0: PEBBLE's "
                f"state entropy (k-NN, k = {entropy_k}) needs k + 1 buffered states, got {self.pebble.num_seed_steps}"
            )
        if self.algo == "prefppo" and self.prefppo.num_envs < entropy_k + 1:
            raise ConfigError(
                f"prefppo.num_envs must be >= {entropy_k + 1}: the state entropy of the first step (k-NN, k = "
                f"{entropy_k}) needs k + 1 states, got {self.prefppo.num_envs}"
            )
        _check_learning_rates(self)

    def _check_methods(self) -> None:
        """Each named method is registered and combines with the loop and observations, as
        the registry declares (reedrl.registry.Method.loops/observations)."""
        obs = self.reward.obs
        algo = _registered("algo", self.algo)
        if algo.name in PREFERENCE_ALGORITHMS:
            algo.check_observations(obs, f"--algo {algo.name}")
        _registered("reward_network", self.reward.network)
        aux = _registered("aux", self.aux)
        if aux.name != "none":
            aux.check_loop(self.algo, f"aux={aux.name}")
            network = aux.extra.get("network")
            if network is not None and self.reward.network != network:
                raise ConfigError(f"aux={aux.name} needs reward.network={network} (REED shares the SAF encoders), "
                                  f"got {self.reward.network!r}")
            aux.check_observations(obs, f"aux={aux.name}")
        bonus = _registered("bonus", self.bonus)
        if bonus.name != "none":
            bonus.check_loop(self.algo, f"bonus={bonus.name}")
        trainer = _registered("reward_trainer", self.reward_trainer)
        if trainer.name != "bt":
            trainer.check_loop(self.algo, f"--reward-trainer {trainer.name}")
            trainer.check_observations(obs, f"--reward-trainer {trainer.name}")
        if trainer.extra.get("stores_crops"):
            self.surf.stored_length(self.pebble.segment_length)  # the shortest crop must keep a step

    @property
    def stored_segment_length(self) -> int:
        """Steps per stored query segment: l, or SURF's l + 2 surf.window (the teacher labels the centre l)."""
        if registry.get("reward_trainer", self.reward_trainer).extra.get("stores_crops"):
            return self.surf.stored_length(self.pebble.segment_length)
        return self.pebble.segment_length

    @property
    def reed_objective(self) -> str | None:
        """``distillation``/``contrastive`` when REED is on, else None."""
        return self.aux.removeprefix("reed-") if self.aux.startswith("reed-") else None

    @property
    def renders_frames(self) -> bool:
        """Whether the training env is rendered for a pixel reward model: ``reward.obs=pixels``
        and a learned reward (``algo=pebble``, or reward reuse). SAC on the ground truth has no
        reward model and ignores ``reward.obs``."""
        return self.reward.obs == "pixels" and (self.algo == "pebble" or self.reward_from is not None)

    @property
    def learns_reward(self) -> bool:
        """Whether the reward is learned from preferences (``pebble``, ``prefppo``)."""
        return self.algo in PREFERENCE_ALGORITHMS

    @property
    def uses_ppo(self) -> bool:
        """Whether the agent is PPO (``ppo``, ``prefppo``) rather than SAC."""
        return self.algo in ("ppo", "prefppo")

    @property
    def aux_task(self) -> str | None:
        """The auxiliary task's name in ``reedrl.reed.task.TASKS`` (``spr``, ``image-aug``), or None."""
        return registry.get("aux", self.aux).extra.get("task")

    @property
    def aux_objective(self) -> str | None:
        """``distillation``/``contrastive`` of the auxiliary task, or None."""
        return registry.get("aux", self.aux).extra.get("objective")

    @property
    def capacity(self) -> int:
        return self.replay_capacity if self.replay_capacity is not None else self.steps

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunConfig:
        return _build(cls, data, prefix="")


def _check_learning_rates(config: Any, prefix: str = "") -> None:
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            _check_learning_rates(value, f"{prefix}{f.name}.")
        elif (f.name == "lr" or f.name.endswith("_lr")) and isinstance(value, (int, float)) and value <= 0:
            raise ConfigError(f"{prefix}{f.name} must be positive, got {value}")


def _build(cls: type, data: dict[str, Any], prefix: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"unknown config key {prefix}{sorted(unknown)[0]}; valid keys: {', '.join(sorted(names))}")
    kwargs = {}
    for name, value in data.items():
        hint = hints[name]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            kwargs[name] = _build(hint, value, f"{prefix}{name}.")
        else:
            kwargs[name] = _coerce(value, hint, f"{prefix}{name}")
    return cls(**kwargs)


def _coerce(value: Any, hint: Any, key: str) -> Any:
    """Coerce JSON/YAML/CLI values to the field's type (tuples from lists, ints to floats)."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple and isinstance(value, (list, tuple)):
        return tuple(_coerce(v, args[0], key) for v in value)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key} expects a mapping, got {value!r}")
        return dict(value)
    if hint is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} expects true/false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise ConfigError(f"{key} expects an integer, got {value!r}")
        return value
    if hint is str and not isinstance(value, str):
        raise ConfigError(f"{key} expects a string, got {value!r}")
    return value


def parse_override(text: str) -> tuple[str, Any]:
    """``"sac.actor_lr=1e-3"`` -> ``("sac.actor_lr", 0.001)`` (values parsed as YAML)."""
    if "=" not in text:
        raise ConfigError(f"override {text!r} must look like key=value (e.g. sac.actor_lr=1e-3)")
    key, raw = text.split("=", 1)
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError:
        value = raw
    # YAML reads 1e-3 as a string (it wants 1.0e-3); accept the usual float spellings.
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            pass
    return key.strip(), value


FREE_MAPPINGS = ("env_kwargs", "pebble.teacher_overrides")
"""Mapping-valued fields whose keys are the user's (``env_kwargs.seed_offset=3`` adds one)."""


def nested_update(data: dict[str, Any], dotted: dict[str, Any]) -> dict[str, Any]:
    """Apply ``{"sac.actor_lr": 1e-3}``-style overrides to a nested dict (a copy)."""
    result = json.loads(json.dumps(data))
    for key, value in dotted.items():
        parts = key.split(".")
        node = result
        for i, part in enumerate(parts[:-1]):
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"unknown config key {'.'.join(parts[: i + 1])} (in override {key})")
            node = node[part]
        if parts[-1] not in node and ".".join(parts[:-1]) not in FREE_MAPPINGS:
            valid = ", ".join(sorted(node))
            raise ConfigError(f"unknown config key {key}; valid keys here: {valid}")
        node[parts[-1]] = value
    return result


def field_docstring(key: str) -> str:
    """The docstring written under config field ``key`` (dotted, ``pebble.feedback``), on one
    line with reST markup dropped: what ``--help`` and ``reedrl tasks`` show for it."""
    cls: Any = RunConfig
    parts = key.split(".")
    for part in parts[:-1]:
        cls = typing.get_type_hints(cls)[part]
    return _attribute_docstrings(cls).get(parts[-1], "")


@functools.cache
def _attribute_docstrings(cls: type) -> dict[str, str]:
    """Field name -> the string literal right after its annotated assignment in ``cls``'s source."""
    source = textwrap.dedent(inspect.getsource(cls))
    body = ast.parse(source).body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, following in zip(body, body[1:], strict=False):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant) and isinstance(following.value.value, str)):
            docs[node.target.id] = " ".join(following.value.value.replace("``", "").split())
    return docs
