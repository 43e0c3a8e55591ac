"""Replay buffer with episode bookkeeping, whole-buffer relabelling and segment sampling."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from reedrl.data.frames import FrameStore
from reedrl.data.ring_files import load_ring_array, save_ring_array
from reedrl.data.segments import Segments
from reedrl.errors import ConfigError

RewardFunction = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Maps ``obs (N, obs_dim)``, ``actions (N, act_dim)`` to rewards ``(N,)``."""
RewardBonusFunction = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
"""Maps ``obs``, ``actions`` as :data:`RewardFunction` to ``(rewards (N,), bonuses (N,))``."""

_ARRAYS = ("obs", "actions", "rewards", "true_rewards", "next_obs", "terminated")
_REWRITTEN_ARRAYS = ("rewards",)  # relabel rewrites every row: saved whole, never linked


def _previous_save(previous: Path | None, capacity: int) -> tuple[Path, int] | None:
    """``(folder, total_added)`` of a previous save of a buffer of this capacity, else None."""
    if previous is None:
        return None
    try:
        meta = json.loads((previous / "meta.json").read_text())
    except (OSError, ValueError):
        return None
    return (previous, int(meta["total_added"])) if meta.get("capacity") == capacity else None


class ReplayBuffer:
    """A ring buffer of transitions stored as numpy arrays.

    Besides the usual ``(s, a, r, s', terminated)`` it keeps the ground-truth reward (for the
    teacher; the agent trains on ``rewards``, which PEBBLE overwrites with r_hat) and where each
    episode starts, so segments can be drawn from recent complete episodes (SPEC.md, "Query
    selection"). Episodes are contiguous modulo the capacity.

    With ``frame_shape`` (a pixel reward model) it also keeps a :class:`FrameStore` in
    :attr:`frames`, written by the same ``add`` calls so a buffer index names the same
    transition in both: one uint8 frame per step plus one per episode end.

    With ``bonuses=True`` it keeps a per-transition reward bonus next to ``rewards`` (RUNE's
    ensemble std), written by ``add`` and rewritten with the rewards by
    :meth:`relabel_with_bonus`; how much of it the agent sees is the loop's choice.

    With ``sim_state_dim`` it keeps each step's simulator state ``(sim_state_dim,)`` float64
    (the state of ``obs``, e.g. DMC's ``physics.get_state()``) in :attr:`sim_states`, so a
    query's clips can be rendered later (the human teacher, :mod:`reedrl.human.clips`).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        capacity: int,
        frame_shape: tuple[int, ...] | None = None,
        bonuses: bool = False,
        sim_state_dim: int | None = None,
    ) -> None:
        if capacity <= 0:
            raise ConfigError(f"replay capacity must be positive, got {capacity}")
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, capacity
        self.frames: FrameStore | None = (
            FrameStore(capacity, frame_shape) if frame_shape is not None else None
        )
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros((capacity, act_dim), dtype=np.float32)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.true_rewards = np.zeros(capacity, dtype=np.float32)
        self.terminated = np.zeros(capacity, dtype=np.float32)
        self.bonuses: np.ndarray | None = np.zeros(capacity, dtype=np.float32) if bonuses else None
        self.sim_states: np.ndarray | None = (
            np.zeros((capacity, sim_state_dim), dtype=np.float64) if sim_state_dim is not None else None
        )
        self.total_added = 0
        # Complete episodes as (global index of first step, length); global = count since creation.
        self._episodes: list[tuple[int, int]] = []
        self._episode_start = 0

    # ------------------------------------------------------------------ writing
    def __len__(self) -> int:
        return min(self.total_added, self.capacity)

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: float,
        true_reward: float,
        next_obs: np.ndarray,
        terminated: bool,
        episode_end: bool,
        frame: np.ndarray | None = None,
        next_frame: np.ndarray | None = None,
        bonus: float = 0.0,
        sim_state: np.ndarray | None = None,
    ) -> None:
        """Store one transition; ``episode_end`` (terminated or truncated) closes the episode.

        With a frame store: ``frame`` is the uint8 frame of ``obs`` (required) and
        ``next_frame`` that of ``next_obs``, kept only when the episode ends here (otherwise
        the next transition's ``frame`` is it) and then required. With simulator states,
        ``sim_state`` is that of ``obs`` (required).
        """
        if self.frames is not None:
            if frame is None or (episode_end and next_frame is None):
                raise ValueError("this buffer stores frames: add needs frame (and next_frame at an episode end)")
            self.frames.add(frame, next_frame if episode_end else None)
        i = self.total_added % self.capacity
        self.obs[i] = obs
        self.actions[i] = action
        self.rewards[i] = reward
        self.true_rewards[i] = true_reward
        self.next_obs[i] = next_obs
        self.terminated[i] = terminated
        if self.bonuses is not None:
            self.bonuses[i] = bonus
        if self.sim_states is not None:
            if sim_state is None:
                raise ValueError("this buffer stores simulator states: add needs sim_state")
            self.sim_states[i] = sim_state
        self.total_added += 1
        if episode_end:
            self._episodes.append((self._episode_start, self.total_added - self._episode_start))
            self._episode_start = self.total_added
        # At every add, not only at episode ends: the running episode overwrites older ones
        # mid-episode, and an episode with a row overwritten must not be read (segments, REED
        # pairs, reference returns would mix two episodes).
        self._drop_overwritten_episodes()

    def _drop_overwritten_episodes(self) -> None:
        oldest_kept = self.total_added - self.capacity
        first_valid = 0
        while first_valid < len(self._episodes) and self._episodes[first_valid][0] < oldest_kept:
            first_valid += 1
        if first_valid:
            del self._episodes[:first_valid]

    def relabel(self, reward_fn: RewardFunction, chunk_size: int = 65_536, frames: bool = False) -> None:
        """Overwrite ``rewards`` of every stored transition with ``reward_fn`` (wrap included).

        B-Pref stops at the write index once the buffer has wrapped; we relabel all of it.
        ``frames=True`` hands ``reward_fn`` each chunk's uint8 frames (views of the frame store,
        not copies) instead of its states.
        """
        for start, stop, observations, actions in self._relabel_chunks(chunk_size, frames):
            self.rewards[start:stop] = reward_fn(observations, actions)

    def relabel_with_bonus(self, reward_bonus_fn: RewardBonusFunction, chunk_size: int = 65_536, frames: bool = False) -> None:
        """As :meth:`relabel`, rewriting ``rewards`` and ``bonuses`` from one call per chunk."""
        if self.bonuses is None:
            raise ValueError("relabel_with_bonus: this buffer stores no bonuses (ReplayBuffer(..., bonuses=True))")
        for start, stop, observations, actions in self._relabel_chunks(chunk_size, frames):
            self.rewards[start:stop], self.bonuses[start:stop] = reward_bonus_fn(observations, actions)

    def _relabel_chunks(self, chunk_size: int, frames: bool) -> Iterator[tuple[int, int, np.ndarray, np.ndarray]]:
        if frames and self.frames is None:
            raise ValueError("relabel(frames=True): this buffer stores no frames")
        observations = self.frames.stored if frames and self.frames is not None else self.obs
        size = len(self)
        for start in range(0, size, chunk_size):
            stop = min(start + chunk_size, size)
            yield start, stop, observations[start:stop], self.actions[start:stop]

    # ------------------------------------------------------------------ reading
    def sample_indices(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """``batch_size`` indices drawn uniformly with replacement from the stored transitions."""
        if len(self) == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        return rng.integers(0, len(self), size=batch_size)

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """A uniform minibatch as a dict of arrays (``obs, actions, rewards, next_obs, not_terminated``)."""
        return self.gather(self.sample_indices(batch_size, rng))

    def gather(self, index: np.ndarray) -> dict[str, np.ndarray]:
        """The transitions at ring indices ``index`` as :meth:`sample` returns them."""
        return {
            "obs": self.obs[index],
            "actions": self.actions[index],
            "rewards": self.rewards[index],
            "next_obs": self.next_obs[index],
            "not_terminated": 1.0 - self.terminated[index],
        }

    @property
    def num_episodes(self) -> int:
        """Complete episodes still fully stored."""
        return len(self._episodes)

    def recent_episode_returns(self, count: int) -> np.ndarray:
        """Ground-truth returns of the last ``count`` complete stored episodes."""
        returns = [self._episode_true_rewards(start, length).sum() for start, length in self._episodes[-count:]]
        return np.asarray(returns, dtype=np.float64)

    def _episode_true_rewards(self, start: int, length: int) -> np.ndarray:
        return self.true_rewards[(start + np.arange(length)) % self.capacity]

    def sample_segments(
        self, count: int, length: int, rng: np.random.Generator, recent_episodes: int = 100
    ) -> Segments:
        """``count`` segments of ``length`` steps from the last ``recent_episodes`` complete
        episodes (0: every complete episode stored).

        Episode uniform, start offset uniform in ``[0, T - length]`` (SPEC.md: no clamping to the
        episode end, which would over-sample ends as the ml-reed fork does).
        """
        stored = self._episodes[-recent_episodes:] if recent_episodes > 0 else self._episodes
        episodes = [e for e in stored if e[1] >= length]
        if not episodes:
            raise RuntimeError(f"no complete episode of at least {length} steps in the buffer")
        table = np.asarray(episodes, dtype=np.int64)
        chosen = table[rng.integers(0, len(table), size=count)]
        offsets = rng.integers(0, chosen[:, 1] - length + 1)
        global_starts = chosen[:, 0] + offsets
        index = (global_starts[:, None] + np.arange(length)[None, :]) % self.capacity
        return Segments(
            obs=self.obs[index],
            actions=self.actions[index],
            true_rewards=self.true_rewards[index],
            start_indices=index[:, 0],
            frames=None if self.frames is None else self.frames.frames(index),
        )

    def segment_sim_states(self, start_indices: np.ndarray, length: int) -> np.ndarray:
        """Simulator states ``(N, length, sim_state_dim)`` of the segments starting at ring
        indices ``start_indices`` ``(N,)`` (as :meth:`sample_segments` returns them)."""
        if self.sim_states is None:
            raise ValueError("this buffer stores no simulator states (ReplayBuffer(..., sim_state_dim=P))")
        index = (np.asarray(start_indices, np.int64)[:, None] + np.arange(length)[None, :]) % self.capacity
        return self.sim_states[index]

    def future_pairs(self, k: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Ring indices ``(i, j)`` of every stored transition whose state k steps later is in
        the same episode: ``obs[i]``, ``actions[i]`` -> ``next_obs[j]`` with ``j = i + k - 1``.

        Covers complete episodes still fully stored and the episode in progress (REED's
        SPR dataset, paper Alg. 1).
        """
        runs = list(self._episodes)
        oldest = max(0, self.total_added - self.capacity)
        start = max(self._episode_start, oldest)
        if self.total_added > start:
            runs.append((start, self.total_added - start))
        if not runs:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        table = np.asarray(runs, dtype=np.int64)
        counts = np.maximum(table[:, 1] - k + 1, 0)
        first = np.repeat(table[:, 0], counts)
        offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
        starts = first + offsets
        return starts % self.capacity, (starts + k - 1) % self.capacity

    # ------------------------------------------------------------------ persistence
    def save(self, directory: Path, previous: Path | None = None) -> None:
        """Write the stored part of the buffer into ``directory`` (created).

        ``previous``: the folder of this buffer's last save (the previous checkpoint), whose
        files for rows not written since are linked instead of rewritten (``ring_files``).
        """
        directory.mkdir(parents=True, exist_ok=True)
        size = len(self)
        since = _previous_save(previous, self.capacity)
        for name in _ARRAYS:
            if name in _REWRITTEN_ARRAYS:
                np.save(directory / f"{name}.npy", getattr(self, name)[:size])
            else:
                save_ring_array(directory, name, getattr(self, name)[:size], self.capacity, self.total_added, since)
        if self.bonuses is not None:  # relabelled with the rewards: saved whole like them
            np.save(directory / "bonuses.npy", self.bonuses[:size])
        if self.sim_states is not None:  # written once per row, like obs
            save_ring_array(directory, "sim_states", self.sim_states[:size], self.capacity, self.total_added, since)
        meta = {
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "capacity": self.capacity,
            "total_added": self.total_added,
            "episodes": self._episodes,
            "episode_start": self._episode_start,
            "bonuses": self.bonuses is not None,
        }
        if self.sim_states is not None:
            meta["sim_state_dim"] = int(self.sim_states.shape[1])
        (directory / "meta.json").write_text(json.dumps(meta))
        if self.frames is not None:
            self.frames.save(directory / "frames", previous / "frames" if since is not None else None)

    @classmethod
    def load(cls, directory: Path) -> ReplayBuffer:
        meta = json.loads((directory / "meta.json").read_text())
        # Buffers saved before bonuses existed have no "bonuses" key.
        buffer = cls(meta["obs_dim"], meta["act_dim"], meta["capacity"], bonuses=bool(meta.get("bonuses", False)),
                     sim_state_dim=meta.get("sim_state_dim"))
        for name in _ARRAYS + (("bonuses",) if buffer.bonuses is not None else ()) + (("sim_states",) if buffer.sim_states is not None else ()):
            load_ring_array(directory, name, getattr(buffer, name))
        buffer.total_added = meta["total_added"]
        buffer._episodes = [tuple(e) for e in meta["episodes"]]
        buffer._episode_start = meta["episode_start"]
        if (directory / "frames").is_dir():
            buffer.frames = FrameStore.load(directory / "frames")
            if buffer.frames.total_added != buffer.total_added or buffer.frames.capacity != buffer.capacity:
                raise ValueError(f"{directory}: the frame store does not match the buffer")
        return buffer
