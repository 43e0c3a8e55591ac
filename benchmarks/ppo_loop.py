"""Whole-loop throughput of PPO and PrefPPO on walker-walk at the paper's settings.

Not a test: ``python benchmarks/ppo_loop.py`` (``--quick``: one rollout per figure). Figures:

- ``vector_env/sync``, ``vector_env/async`` and ``vector_env/sharded``: env steps/s of
  gymnasium's SyncVectorEnv and AsyncVectorEnv and of reedrl's ShardedVectorEnv (2 workers) over
  32 walker envs with zero actions (what ``prefppo.vector_env`` chooses between);
- ``update/analytic`` and ``update/autograd``: ms per minibatch of ``PPOAgent.update`` at the
  paper's walker sizes (3 x 256 tanh trunks, minibatch 128, one epoch over 16k random samples)
  with the hand-written gradient (``ppo.gradient=analytic``, the default) and with autograd
  (the reference), measured alternately in ``--rounds`` rounds; ``update/speedup`` their ratio;
- ``ppo``, ``prefppo`` and ``prefppo+reed-contrastive``: environment steps/s of the whole loop
  (collection, GAE, the PPO update; PrefPPO: r_hat at collection, its sessions and REED's SPR
  epochs) from the loop's own events, over ``--rollouts`` rollouts of 32 envs x 500 steps after
  a warm-up of the two rollouts of the unsupervised phase (and PrefPPO's first session); each
  measured PrefPPO rollout is followed by a session (K = one rollout); these use the default
  ``prefppo.vector_env=auto`` (sharded at the benchmark's 2 threads), and ``ppo/sync`` is PPO
  with ``prefppo.vector_env=sync``, ``ppo/autograd`` with ``ppo.gradient=autograd``.

Against Stable-Baselines3's PPO at the same settings: ``../shared/bench/sb3/side_by_side.sh --only
ppo`` measures both sides in one invocation (run it on an idle machine; figures of different
runs or machines are never compared). Writes ``benchmarks/results/ppo_loop.json`` with the
machine description.
"""

from __future__ import annotations

import argparse
import functools
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from reedrl.agents import PPOAgent, PPOConfig, PPORollout
from reedrl.algorithms.prefppo import PrefPPOLoop, PrefPPOState
from reedrl.envs import make_env
from reedrl.envs.sharded import ShardedVectorEnv
from reedrl.runs.presets import resolve_config
from reedrl.runs.train import build_ppo_components, new_run

TASK = "walker-walk"


def machine() -> dict[str, Any]:
    from throughput import machine as describe  # the same description as the other benchmarks

    return describe()


def vector_env_rate(kind: str, steps: int) -> float:
    fns = [functools.partial(make_env, TASK, seed=0)] * 32
    if kind == "sharded":
        envs: gym.vector.VectorEnv = ShardedVectorEnv(fns, num_workers=2)
    else:
        cls = gym.vector.SyncVectorEnv if kind == "sync" else gym.vector.AsyncVectorEnv
        envs = cls(fns, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    envs.reset(seed=list(range(32)))
    actions = np.zeros((32, 6), np.float32)
    started = time.perf_counter()
    for _ in range(steps):
        envs.step(actions)
    rate = steps * 32 / (time.perf_counter() - started)
    envs.close()
    return rate


def update_ms_per_minibatch(rounds: int, samples: int) -> dict[str, dict[str, float]]:
    """ms per minibatch of one-epoch updates at walker's sizes, the two gradients alternately."""
    rng = np.random.default_rng(0)
    obs_dim, act_dim = 24, 6
    agents = {gradient: PPOAgent(obs_dim, act_dim, PPOConfig(gradient=gradient), generator=torch.Generator().manual_seed(0))
              for gradient in ("analytic", "autograd")}
    obs = rng.normal(size=(samples, 1, obs_dim)).astype(np.float32)
    acted = agents["analytic"].act(obs[:, 0])
    rollout = PPORollout(obs=obs, raw_actions=acted.raw_actions[:, None], log_probs=acted.log_probs[:, None],
                         advantages=rng.normal(size=(samples, 1)).astype(np.float32),
                         returns=rng.normal(size=(samples, 1)).astype(np.float32), values=acted.values[:, None])
    minibatches = -(-samples // PPOConfig().batch_size)
    times: dict[str, list[float]] = {gradient: [] for gradient in agents}
    for round_ in range(rounds + 1):  # round 0 warms up
        for gradient, agent in agents.items():
            started = time.perf_counter()
            agent.update(rollout, epochs=1)
            if round_:
                times[gradient].append((time.perf_counter() - started) / minibatches * 1e3)
    figures = {f"update/{g}": {"ms_per_minibatch": float(np.median(t)), "rounds_ms": t} for g, t in times.items()}
    figures["update/speedup"] = {"ratio": figures["update/autograd"]["ms_per_minibatch"]
                                 / figures["update/analytic"]["ms_per_minibatch"]}
    return figures


def loop_rate(algo: str, aux: str, rollouts: int, vector_env: str = "auto", gradient: str = "analytic") -> dict[str, float]:
    """Env steps/s of the loop after its first (warm-up) rollout."""
    # Warm-up: the two rollouts of the unsupervised phase (walker's first complete episodes end at
    # 32k); then ``rollouts`` measured rollouts, each followed by a session (K = one rollout).
    overrides = {"threads": 2, "eval_every": 10**9, "checkpoint_every": 10**9, "prefppo.unsup_steps": 32_000,
                 "pebble.session_every": 16_000, "steps": 32_000 + 16_000 * rollouts, "prefppo.vector_env": vector_env,
                 "ppo.gradient": gradient}
    if algo == "prefppo":
        overrides |= {"pebble.feedback": 50 * rollouts, "pebble.queries_per_session": 50}  # a session per rollout
    config = resolve_config(TASK, algo=algo, aux=aux, overrides=overrides)
    with tempfile.TemporaryDirectory() as tmp:
        parts = build_ppo_components(config, new_run(config, Path(tmp)), resume=False)
        marks: dict[int, float] = {}

        def emit(name: str, state: PrefPPOState, data: dict) -> None:
            if name in ("update", "session"):  # the first session follows the warm-up's last update
                marks[state.step] = time.perf_counter()

        PrefPPOLoop(parts, PrefPPOState(), emit).run()
        parts.envs.close()
    # from the end of the warm-up (the first session included) to the end of the last update
    start, end = marks[32_000], marks[32_000 + 16_000 * rollouts]
    return {"env_steps_per_s": 16_000 * rollouts / (end - start), "seconds": end - start, "rollouts": rollouts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one measured rollout per loop figure")
    parser.add_argument("--rollouts", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds of the update figures")
    parser.add_argument("--only", choices=("update", "loop"), help="only the update figures or only the loop ones")
    parser.add_argument("--out", help="default benchmarks/results/ppo_loop.json (with --only X: ppo_loop_X.json)")
    args = parser.parse_args()
    args.out = args.out or str(Path(__file__).parent / "results" / f"ppo_loop{'_' + args.only if args.only else ''}.json")
    rollouts = 1 if args.quick else args.rollouts
    figures: dict[str, dict[str, Any]] = {}

    def write() -> None:  # after every figure: a run cut short keeps what it measured
        result = {"machine": machine(), "torch_threads": torch.get_num_threads(), "figures": figures,
                  "date": time.strftime("%Y-%m-%d %H:%M:%S")}
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=2, sort_keys=True))

    if args.only != "loop":
        figures |= update_ms_per_minibatch(2 if args.quick else args.rounds, 2_048 if args.quick else 16_000)
        for gradient in ("analytic", "autograd"):
            print(f"update/{gradient:9s} {figures[f'update/{gradient}']['ms_per_minibatch']:8.2f} ms per minibatch "
                  f"(median of {len(figures[f'update/{gradient}']['rounds_ms'])} alternating rounds)")
        print(f"update/speedup   {figures['update/speedup']['ratio']:8.2f}x (autograd / analytic, same run)")
        write()
    if args.only != "update":
        for name in ("sync", "async", "sharded"):
            figures[f"vector_env/{name}"] = {"env_steps_per_s": vector_env_rate(name, 100 if args.quick else 300)}
            print(f"vector_env/{name:8s} {figures[f'vector_env/{name}']['env_steps_per_s']:8.0f} env steps/s (32 walker envs)")
            write()
        for algo, aux, vector_env, gradient in (
            ("ppo", "none", "auto", "analytic"), ("ppo", "none", "auto", "autograd"), ("ppo", "none", "sync", "analytic"),
            ("prefppo", "none", "auto", "analytic"), ("prefppo", "reed-contrastive", "auto", "analytic"),
        ):
            name = ((algo if aux == "none" else f"{algo}+{aux}") + ("" if vector_env == "auto" else f"/{vector_env}")
                    + ("" if gradient == "analytic" else f"/{gradient}"))
            figures[name] = loop_rate(algo, aux, rollouts, vector_env, gradient)
            print(f"{name:26s} {figures[name]['env_steps_per_s']:8.0f} env steps/s (whole loop, {rollouts} rollouts of 16k)")
            write()
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
