"""The Python API: train a run, open one, load its learned reward.

>>> import reedrl
>>> run = reedrl.train("walker-walk", aux="reed-contrastive", profile="demo", seed=0)
>>> run.summary["final_eval_return"], run.path
>>> r_hat = reedrl.load_reward(run.path)          # r_hat(obs, actions) -> rewards
>>> env = reedrl.wrappers.LearnedReward(reedrl.make_env("walker-walk", seed=0), run.path)

:func:`train` goes through the same path as ``reedrl train`` (presets, profile, the named
arguments as the CLI's flags, then ``overrides`` as ``--set``; the same checks before anything
is written), so a run made here and one made by the CLI with the same values are the same run.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from reedrl.errors import ConfigError, RunDirectoryError
from reedrl.runs.config import RunConfig
from reedrl.runs.files import CONFIG_FILE, EVAL_FILE, SUMMARY_FILE

__all__ = ["LearnedRewardFunction", "Run", "configure", "load_reward", "resume", "train"]

OPTION_KEYS: dict[str, str] = {
    "teacher": "pebble.teacher",
    "sampler": "pebble.sampler",
    "feedback": "pebble.feedback",
    "steps": "steps",
    "device": "device",
    "reward_from": "reward_from",
    "bonus": "bonus",
    "reward_trainer": "reward_trainer",
    "reward_net": "reward.network",
    "reward_obs": "reward.obs",
}
"""Named options of :func:`train` (and the CLI's flags of the same names) -> config keys."""
PREFERENCE_OPTIONS = ("teacher", "sampler", "feedback")
"""Options only a run that learns its reward reads."""
REWARD_MODEL_OPTIONS = ("reward_net", "reward_obs")
"""Options only a run with a reward model reads (one that learns it, or reuses one)."""


def ignored_options(algo: str, options: Mapping[str, Any]) -> list[str]:
    """The options ``algo`` would ignore: preference options for ``sac``/``ppo``, and reward-model
    options there unless the run reuses a reward (``reward_from``)."""
    if algo not in ("sac", "ppo"):
        return []
    ignored = [name for name in PREFERENCE_OPTIONS if options.get(name) is not None]
    if options.get("reward_from") is None:
        ignored += [name for name in REWARD_MODEL_OPTIONS if options.get(name) is not None]
    return ignored


def configure(
    task: str,
    *,
    algo: str = "pebble",
    aux: str = "none",
    profile: str = "paper",
    seed: int = 0,
    overrides: Mapping[str, Any] | None = None,
    **options: Any,
) -> RunConfig:
    """The resolved config of a run, checked as ``reedrl train`` checks it (no file written).

    ``options`` are the CLI's flags by name (:data:`OPTION_KEYS`: ``feedback``, ``steps``,
    ``teacher``, ``sampler``, ``bonus``, ``reward_trainer``, ...; None: not given);
    ``overrides`` are dotted config keys (``{"sac.actor_lr": 1e-3}``), applied last.
    """
    from reedrl.envs.pixels import default_gl_backend
    from reedrl.runs.presets import resolve_config
    from reedrl.runs.train import check_components

    unknown = sorted(set(options) - set(OPTION_KEYS))
    if unknown:
        raise ConfigError(f"unknown option {unknown[0]!r}; valid options: {', '.join(sorted(OPTION_KEYS))} "
                          "(any config key goes in overrides)")
    if ignored := ignored_options(algo, options):
        raise ConfigError(
            f"{', '.join(ignored)}: algo={algo} trains on the ground-truth reward and learns no reward model, so "
            f"{'these options' if len(ignored) > 1 else 'this option'} would do nothing; use algo="
            f"{'pebble' if algo == 'sac' else 'prefppo'}"
        )
    values = {OPTION_KEYS[name]: value for name, value in options.items() if value is not None}
    values["seed"] = seed
    values.update(overrides or {})
    if values.get("reward.obs") == "pixels":
        # Before the task name is resolved: that imports dm_control/mujoco, which fix their
        # OpenGL backend on import.
        default_gl_backend()
    config = resolve_config(task, algo=algo, profile=profile, overrides=values, aux=aux)
    check_components(config)
    return config


def train(
    task: str,
    *,
    algo: str = "pebble",
    aux: str = "none",
    profile: str = "paper",
    seed: int = 0,
    overrides: Mapping[str, Any] | None = None,
    out: str | Path = "runs",
    name: str | None = None,
    progress: bool = False,
    **options: Any,
) -> Run:
    """Train a run to the end and return it (``reedrl train TASK ...``).

    ``task``: a task name (``walker-walk``), a gymnasium id (``gym/Hopper-v5``) or a factory
    (``"mypkg.envs:make_env"``). ``algo``: ``pebble`` (default), ``prefppo``, ``sac``, ``ppo``;
    ``aux``: ``none``, ``reed-contrastive``, ...; ``profile``: ``paper``, ``bpref``, ``demo``, ``mlreed``.
    ``options`` as in :func:`configure` (``feedback=100, steps=20_000, teacher="mistake"``).
    The run directory is ``out/name`` (default ``TASK-ALGO-sSEED``), as the CLI's.
    """
    from reedrl.runs.train import new_run
    from reedrl.runs.train import train as train_run

    config = configure(task, algo=algo, aux=aux, profile=profile, seed=seed, overrides=overrides, **options)
    run_dir = new_run(config, Path(out), name)
    train_run(run_dir, resume=False, progress=progress, remove_on_setup_failure=True)
    return Run(run_dir.path)


def resume(path: str | Path, *, progress: bool = False, accept_label_loss: bool = False) -> Run:
    """Resume the run in ``path`` from its last checkpoint to the end (``reedrl train --resume``);
    a finished run is returned as it is."""
    from reedrl.envs.pixels import default_gl_backend
    from reedrl.runs.rundir import RunDirectory
    from reedrl.runs.train import check_components
    from reedrl.runs.train import train as train_run

    run_dir = RunDirectory.open(Path(path))
    run = Run(run_dir.path)
    if run.finished:
        return run
    if run_dir.config.renders_frames:
        default_gl_backend()
    check_components(run_dir.config)
    train_run(run_dir, resume=True, progress=progress, accept_label_loss=accept_label_loss)
    return run


@dataclass(frozen=True)
class Run:
    """A run directory, read: its config, summary, evaluation curve and learned reward."""

    path: Path
    """The run directory."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))
        if not (self.path / CONFIG_FILE).is_file():
            raise RunDirectoryError(f"{self.path}: not a reedrl run directory (no config.json)")

    @property
    def config(self) -> RunConfig:
        """The resolved config the run was trained with (``config.json``)."""
        return RunConfig.from_dict(json.loads((self.path / CONFIG_FILE).read_text())["config"])

    @property
    def finished(self) -> bool:
        """Whether the run trained to its last step (``summary.json`` exists)."""
        return (self.path / SUMMARY_FILE).is_file()

    @property
    def summary(self) -> dict[str, Any]:
        """``summary.json``: final evaluation return, feedback used, reward accuracy, times, ..."""
        if not self.finished:
            raise RunDirectoryError(f"{self.path}: the run has not finished (no summary.json); resume it")
        return json.loads((self.path / SUMMARY_FILE).read_text())

    @property
    def evaluations(self) -> list[dict[str, float]]:
        """Every evaluation, oldest first: ``eval.csv``'s rows (``step``, ``eval_return``,
        ``eval_return_std``, ``success_rate``, ``feedback_used``, ``reward_accuracy``, ...)."""
        path = self.path / EVAL_FILE
        if not path.is_file():
            return []
        with open(path, newline="") as f:
            return [{key: _number(value) for key, value in row.items()} for row in csv.DictReader(f)]

    @property
    def curve(self) -> tuple[np.ndarray, np.ndarray]:
        """``(steps, mean evaluation returns)`` as arrays, for plotting."""
        rows = self.evaluations
        return (np.array([row["step"] for row in rows], dtype=np.int64),
                np.array([row["eval_return"] for row in rows], dtype=np.float64))

    def reward(self, device: str = "cpu") -> LearnedRewardFunction:
        """The learned reward r_hat (:func:`load_reward`)."""
        return load_reward(self.path, device=device)


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        return math.nan
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value


class LearnedRewardFunction:
    """A run's learned reward r_hat(s, a): the ensemble's mean, as the loops relabel with.

    ``r_hat(obs, actions)`` takes one transition (``(obs_dim,)``, ``(act_dim,)``) -> a float, or
    a batch (``(N, obs_dim)``, ``(N, act_dim)``) -> ``(N,)`` float32. Observations are the task's
    flat state vector; actions are in ``[-1, 1]`` (reedrl's envs act there; for an env in its own
    action units use :class:`reedrl.wrappers.LearnedReward`, which rescales).
    """

    def __init__(self, model: Any, config: RunConfig, path: Path) -> None:
        self.model, self.config, self.path = model, config, path
        self.obs_dim, self.act_dim = int(model.obs_dim), int(model.act_dim)

    @property
    def task(self) -> str:
        """The task the reward was learned on (canonical name)."""
        return self.config.task

    def __call__(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray | float:
        obs, actions = np.asarray(obs, dtype=np.float32), np.asarray(actions, dtype=np.float32)
        single = obs.ndim == 1
        if single:
            obs, actions = obs[None], actions[None]
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim or actions.shape != (obs.shape[0], self.act_dim):
            raise ValueError(
                f"r_hat of {self.task} takes obs (N, {self.obs_dim}) and actions (N, {self.act_dim}), "
                f"got {obs.shape} and {actions.shape}"
            )
        rewards = self.model.predict(obs, actions)
        return float(rewards[0]) if single else rewards

    def __repr__(self) -> str:
        return f"LearnedRewardFunction(task={self.task!r}, path={str(self.path)!r})"


def load_reward(run_dir: str | Path, device: str = "cpu") -> LearnedRewardFunction:
    """The learned reward of a PEBBLE or PrefPPO run: its final model, or for a run still
    training, its latest checkpoint's. One-line errors for a run that learned none."""
    from reedrl.runs.reward_reuse import load_reward_model
    from reedrl.utils.device import resolve_device

    run = Run(Path(run_dir))
    config = run.config
    if not config.learns_reward:
        source = f" (it reused {config.reward_from}'s: load that)" if config.reward_from else ""
        raise RunDirectoryError(f"{run.path}: algo={config.algo} trained on a fixed reward and learned none{source}")
    model = load_reward_model(run.path, resolve_device(device))
    return LearnedRewardFunction(model, config, run.path)
