"""How far REED's SPR task gets per reward update under cpu-mini's and the paper's settings.

Not a test: ``python benchmarks/spr_convergence.py`` (``--quick``: fewer episodes and updates).
A controlled comparison on one fixed walker-walk buffer (uniform-random actions, so both
settings see the same data): for each setting -- ``cpu-mini`` (Adam lr 1e-4, batch 128, 5
epochs per update; benchmarks/protocols/cpu-mini.yaml) and ``paper`` (Paper T5 walker: SGD lr
1e-3, batch 12, 20 epochs) -- and each objective, a fresh SAF reward ensemble with its REED
hook runs ``--updates`` updates over the buffer, and after each the held-out rows (never
trained on) are scored by

- ``holdout_top1`` at a common batch of 128 rows: the share of rows whose own target is the
  nearest of the batch's 128 to its prediction (chance 1/128), so the two settings compare;
- the hook's own ``reed/holdout_loss`` and ``reed/holdout_top1`` (in its training-size batches).

Writes ``benchmarks/results/spr_convergence.json`` with the machine description.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reedrl.algorithms.hooks import SessionContext
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.replay import ReplayBuffer
from reedrl.envs import make_env
from reedrl.reed.losses import top1_accuracy
from reedrl.reed.sources import held_out
from reedrl.reed.task import REEDHook
from reedrl.rewards import RewardEnsemble
from reedrl.runs.presets import resolve_config

TASK = "walker-walk"
SETTINGS = {
    "cpu-mini": {"reed.optimizer": "adam", "reed.lr": 1e-4, "reed.batch_size": 128, "reed.epochs": 5},
    "paper": {},  # Paper T5 walker: the preset
}
EVAL_BATCH = 128


def random_buffer(episodes: int, seed: int = 0) -> ReplayBuffer:
    env = make_env(TASK, seed=seed)
    rng = np.random.default_rng(seed)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    buffer = ReplayBuffer(obs_dim, act_dim, capacity=episodes * env.episode_length)
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed * 1000 + episode)
        done = False
        while not done:
            action = rng.uniform(-1, 1, act_dim).astype(np.float32)
            next_obs, reward, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
            buffer.add(obs, action, 0.0, float(reward), next_obs, terminated, done)
            obs = next_obs
    return buffer


def common_top1(hook: REEDHook, buffer: ReplayBuffer) -> float:
    source = hook.task.source(buffer, hook.device)
    rows = np.flatnonzero(held_out(source.buffer_rows, hook.config.holdout_fraction, hook.config.holdout_block))
    scores = []
    hook.network.eval()
    with torch.no_grad():
        for start in range(0, len(rows) - EVAL_BATCH + 1, EVAL_BATCH):
            scores.append(top1_accuracy(*hook.task.forward(hook.network, source.rows(rows[start : start + EVAL_BATCH]))))
    return float(np.mean(scores))


def run(setting: str, objective: str, buffer: ReplayBuffer, updates: int, holdout_block: int = 1) -> list[dict[str, Any]]:
    overrides = {**SETTINGS[setting], "reed.holdout_block": holdout_block}
    config = resolve_config(TASK, aux=f"reed-{objective}", overrides=overrides)
    generator = torch.Generator().manual_seed(0)
    model = RewardEnsemble(buffer.obs_dim, buffer.act_dim, config.reward, device="cpu", generator=generator)
    hook = REEDHook(config.reed, objective, model, torch.Generator().manual_seed(1))
    preferences = PreferenceDataset.in_memory(buffer.obs_dim, buffer.act_dim, config.pebble.segment_length)
    rows = []
    for update in range(updates):
        context = SessionContext(0, update, buffer, model, preferences, np.random.default_rng(update))
        started = time.perf_counter()
        metrics = hook.before_reward_update(context)
        rows.append({
            "update": update + 1,
            "seconds": time.perf_counter() - started,
            "steps": metrics["reed/steps"],
            "holdout_top1_at_128": common_top1(hook, buffer),
            "holdout_loss": metrics["reed/holdout_loss"],
            "holdout_top1": metrics["reed/holdout_top1"],
            "train_loss": metrics["reed/train_loss"],
        })
        r = rows[-1]
        print(f"{setting:9s} {objective:12s} update {r['update']}: top1@128 {r['holdout_top1_at_128']:.3f}  "
              f"holdout loss {r['holdout_loss']:.3f}  ({r['steps']:.0f} SGD steps, {r['seconds']:.0f} s)", flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--updates", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--holdout-block", type=int, default=1,
                        help="reed.holdout_block: 1 holds out single rows (the default), 1000 whole walker episodes")
    parser.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    parser.add_argument("--objectives", nargs="+", choices=["contrastive", "distillation"], default=["contrastive", "distillation"])
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "spr_convergence.json"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    episodes, updates = (2, 2) if args.quick else (args.episodes, args.updates)
    buffer = random_buffer(episodes)
    results = {f"{setting}/{objective}": run(setting, objective, buffer, updates, args.holdout_block)
               for setting in args.settings for objective in args.objectives}
    from throughput import machine

    out = {"machine": machine(), "task": TASK, "transitions": len(buffer), "eval_batch": EVAL_BATCH,
           "settings": {k: SETTINGS[k] for k in args.settings}, "holdout_block": args.holdout_block,
           "held_out_transitions": int(held_out(np.arange(len(buffer)), resolve_config(TASK, aux="reed-contrastive").reed.holdout_fraction,
                                                 args.holdout_block).sum()), "results": results, "date": time.strftime("%Y-%m-%d %H:%M:%S")}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, sort_keys=True))
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
