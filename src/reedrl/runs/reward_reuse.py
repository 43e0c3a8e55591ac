"""Reward reuse (paper App. H.2): freeze a run's learned reward and train SAC from scratch on it.

A finished PEBBLE run writes its final reward model to ``RUN/reward_model.pt``; a run with
``algo=sac`` and ``reward_from=RUN`` loads it with every parameter frozen and relabels each
new transition with it, instead of the environment's reward. ``RUN/reward_source.json`` in the
reusing run records where the reward came from (the source run's config).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch

from reedrl.errors import ConfigError, RunDirectoryError
from reedrl.rewards import RewardEnsemble
from reedrl.runs.config import RunConfig
from reedrl.runs.files import CONFIG_FILE, REWARD_MODEL_FILE, REWARD_SOURCE_FILE


def save_reward_model(run_path: Path, model: RewardEnsemble) -> Path:
    """Write the final reward model of a run atomically."""
    path = Path(run_path) / REWARD_MODEL_FILE
    tmp = path.with_name(f".{path.name}.tmp")
    payload = {"obs_dim": model.obs_dim, "act_dim": model.act_dim, "state_dict": model.state_dict()}
    torch.save(payload, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def source_config(source: Path) -> dict[str, Any]:
    """The ``config.json`` of a run whose reward can be reused; clear errors otherwise."""
    source = Path(source)
    config_path = source / CONFIG_FILE
    if not config_path.is_file():
        raise RunDirectoryError(f"reward_from={source}: not a reedrl run directory (no config.json)")
    meta = json.loads(config_path.read_text())
    if meta.get("config", {}).get("algo") != "pebble":
        raise RunDirectoryError(f"reward_from={source}: the run did not learn a reward (algo={meta.get('config', {}).get('algo')})")
    if not (source / REWARD_MODEL_FILE).is_file():
        raise RunDirectoryError(f"reward_from={source}: no {REWARD_MODEL_FILE}; the run has not finished")
    return meta


def check_reward_source(config: RunConfig) -> dict[str, Any]:
    """Validate ``config.reward_from`` against ``config`` (same task) and return the source meta."""
    assert config.reward_from is not None
    meta = source_config(Path(config.reward_from))
    task = meta["config"]["task"]
    if task != config.task:
        raise RunDirectoryError(f"reward_from={config.reward_from} learned a reward for {task}, not for {config.task}")
    observes = (meta["config"].get("reward") or {}).get("obs", "state")
    if observes != config.reward.obs:
        raise ConfigError(
            f"reward_from={config.reward_from} is a reward on {observes} observations: "
            f"set reward.obs={observes} (--reward-obs {observes}) so this run feeds it {observes}"
        )
    return meta


def load_frozen_reward(
    config: RunConfig, device: torch.device, frame_shape: tuple[int, int, int] | None = None
) -> RewardEnsemble:
    """The source run's final reward model on ``device``, in eval mode, with no trainable parameter.

    ``frame_shape`` is the shape of this run's frames when the reward observes pixels."""
    check_reward_source(config)
    return load_reward_model(Path(config.reward_from), device, frame_shape)


def load_reward_model(
    run_path: Path, device: torch.device, frame_shape: tuple[int, int, int] | None = None
) -> RewardEnsemble:
    """Run ``run_path``'s reward model, frozen and in eval mode: its final one
    (``reward_model.pt``), else -- a run still training -- its latest checkpoint's.

    ``frame_shape`` is needed for a reward that observes pixels."""
    run_path = Path(run_path)
    meta = json.loads((run_path / CONFIG_FILE).read_text())
    source = RunConfig.from_dict(meta["config"])
    if source.reward.obs == "pixels" and frame_shape is None:
        raise ConfigError(f"{run_path}: its reward observes pixels (reward.obs=pixels); it scores frames, not states")
    final = run_path / REWARD_MODEL_FILE
    if final.is_file():
        payload = torch.load(final, map_location=device, weights_only=False)
        obs_dim, act_dim, state_dict = payload["obs_dim"], payload["act_dim"], payload["state_dict"]
    else:
        obs_dim, act_dim, state_dict = _checkpointed_reward(run_path, source, device)
    observation = frame_shape if source.reward.obs == "pixels" else obs_dim
    model = RewardEnsemble(observation, act_dim, source.reward, device=device, generator=torch.Generator(device=device))
    model.load_state_dict(state_dict)
    model.requires_grad_(False)
    return model.eval()


def _checkpointed_reward(run_path: Path, config: RunConfig, device: torch.device) -> tuple[int, int, dict[str, Any]]:
    """(obs_dim, act_dim, state_dict) of the reward model in the run's latest checkpoint."""
    from reedrl.envs import make_env
    from reedrl.runs.rundir import RunDirectory

    checkpoint = RunDirectory(run_path, config).latest_checkpoint()
    if checkpoint is None:
        raise RunDirectoryError(f"{run_path}: no reward model yet (no {REWARD_MODEL_FILE} and no checkpoint)")
    saved = torch.load(checkpoint / "state.pt", map_location=device, weights_only=False)
    env = make_env(config.task, seed=0, episode_length=config.episode_length, env_kwargs=config.env_kwargs)
    dims = int(env.observation_space.shape[0]), int(env.action_space.shape[0])
    env.close()
    return (*dims, saved["reward_model"])


def write_reward_source(run_path: Path, config: RunConfig) -> None:
    meta = check_reward_source(config)
    (Path(run_path) / REWARD_SOURCE_FILE).write_text(json.dumps({"path": str(Path(config.reward_from).resolve()), **meta}, indent=2))
