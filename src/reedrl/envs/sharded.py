"""A vector env that steps its envs in a few worker processes, each a ``SyncVectorEnv`` shard.

gymnasium's ``AsyncVectorEnv`` runs one process per env: with 32 envs on 2 cores the pipe
round trip and the context switches of 32 processes cost more than a ~0.5 ms DMC step they
parallelise (measured slower than ``SyncVectorEnv``, see ``benchmarks/ppo_loop.py``).
``ShardedVectorEnv`` runs ``num_workers`` processes (one per core), each stepping a contiguous
shard of the envs in order; one message per worker and call. Envs are independent, so every
env's observations, rewards and flags are exactly those of ``SyncVectorEnv`` over the same env
functions (``tests/envs/test_sharded.py``).

Only what the PPO loop uses: ``reset(seed=[...], options={"reset_mask": mask})`` and ``step``
with gymnasium's autoreset disabled (the loop resets, seeded), and ``close``. Infos are
gymnasium's vector-info dicts (a value array and a ``_key`` mask per key), merged over shards.
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np


def _worker(conn: Connection, env_fns: list[Callable[[], gym.Env]]) -> None:
    """Serve ``reset``/``step``/``close`` for one shard until told to close."""
    envs = None
    try:
        envs = gym.vector.SyncVectorEnv(env_fns, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
        conn.send(("ready", (envs.single_observation_space, envs.single_action_space)))
        while True:
            command, payload = conn.recv()
            if command == "reset":
                seeds, mask = payload
                conn.send(("ok", envs.reset(seed=seeds, options=None if mask is None else {"reset_mask": mask})))
            elif command == "step":
                conn.send(("ok", envs.step(payload)))
            elif command == "close":
                conn.send(("ok", None))
                return
            else:
                raise ValueError(f"unknown command {command!r}")
    except (KeyboardInterrupt, EOFError):
        return
    except BaseException:  # noqa: BLE001 -- report any failure of the shard to the parent
        conn.send(("error", traceback.format_exc()))
    finally:
        if envs is not None:
            envs.close()
        conn.close()


def _merge_infos(parts: Sequence[dict[str, Any]], sizes: Sequence[int]) -> dict[str, Any]:
    """Concatenate per-shard vector infos; a key a shard lacks is zeros with a False mask."""
    merged: dict[str, Any] = {}
    keys = [k for k in dict.fromkeys(k for part in parts for k in part) if not k.startswith("_")]
    for key in keys:
        template = next(np.asarray(part[key]) for part in parts if key in part)
        values, masks = [], []
        for part, size in zip(parts, sizes, strict=True):
            if key in part:
                values.append(np.asarray(part[key]))
                masks.append(np.asarray(part.get(f"_{key}", np.ones(size, bool))))
            else:
                values.append(np.zeros((size, *template.shape[1:]), template.dtype))
                masks.append(np.zeros(size, bool))
        merged[key] = np.concatenate(values)
        merged[f"_{key}"] = np.concatenate(masks)
    return merged


class ShardedVectorEnv(gym.vector.VectorEnv):
    """``len(env_fns)`` envs in ``num_workers`` processes (contiguous shards, sizes differing by
    at most one). ``env_fns`` must be picklable (e.g. ``functools.partial(make_env, ...)``)."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], num_workers: int = 2, start_method: str = "forkserver") -> None:
        if not isinstance(num_workers, int) or isinstance(num_workers, bool) or num_workers < 1:
            raise ValueError(f"num_workers must be a positive integer, got {num_workers!r}")
        self.num_envs = len(env_fns)
        if self.num_envs < 1:
            raise ValueError("ShardedVectorEnv needs at least one env")
        num_workers = min(num_workers, self.num_envs)
        bounds = np.linspace(0, self.num_envs, num_workers + 1).round().astype(int)
        self._slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self._sizes = [s.stop - s.start for s in self._slices]
        context = mp.get_context(start_method)
        if start_method == "forkserver":
            # Workers fork from a server that has imported the simulators once (effective when
            # the server starts, i.e. the first time in a process), not from this process with
            # its torch threads; each worker then starts in well under a second.
            context.set_forkserver_preload(["reedrl.envs"])
        self._conns: list[Connection] = []
        self._processes: list[Any] = []
        for shard in self._slices:
            parent, child = context.Pipe()
            process = context.Process(target=_worker, args=(child, list(env_fns[shard])), daemon=True)
            process.start()
            child.close()
            self._conns.append(parent)
            self._processes.append(process)
        self._closed = False
        spaces = self._receive_all()
        self.single_observation_space, self.single_action_space = spaces[0]
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.metadata = {"autoreset_mode": gym.vector.AutoresetMode.DISABLED}

    def _receive_all(self) -> list[Any]:
        results = []
        for conn in self._conns:
            status, payload = conn.recv()
            if status == "error":
                self.close(terminate=True)
                raise RuntimeError(f"ShardedVectorEnv worker failed:\n{payload}")
            results.append(payload)
        return results

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} envs")
        mask = None if options is None or "reset_mask" not in options else np.asarray(options["reset_mask"], bool)
        for conn, shard in zip(self._conns, self._slices, strict=True):
            conn.send(("reset", (seeds[shard], None if mask is None else mask[shard])))
        results = self._receive_all()
        obs = np.concatenate([r[0] for r in results])
        return obs, _merge_infos([r[1] for r in results], self._sizes)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        actions = np.asarray(actions)
        for conn, shard in zip(self._conns, self._slices, strict=True):
            conn.send(("step", actions[shard]))
        results = self._receive_all()
        obs, rewards, terminated, truncated = (np.concatenate([r[i] for r in results]) for i in range(4))
        return obs, rewards, terminated, truncated, _merge_infos([r[4] for r in results], self._sizes)

    def close(self, terminate: bool = False, **kwargs: Any) -> None:
        if getattr(self, "_closed", True):
            return
        self._closed = True
        for conn in self._conns:
            try:
                if not terminate:
                    conn.send(("close", None))
                    conn.recv()
            except (BrokenPipeError, EOFError, ConnectionResetError):
                pass
            conn.close()
        for process in self._processes:
            process.join(timeout=5)
            if process.is_alive():
                process.terminate()
