"""SURF's growing pool of unlabelled segment pairs, kept as positions in the replay buffer.

Every feedback session adds ``M * inv_label_ratio`` pairs drawn uniformly from recent complete
episodes (SURF ``put_unlabeled_queries``, BASELINES.md section 1: a FIFO of 5e5 pairs never
cleared, so it grows across sessions). SURF keeps copies of the segments; the replay buffer
never rewrites a stored observation or action (a relabel rewrites rewards only), so the pool
keeps each pair's two *global* start indices (count of transitions added before it) and reads
the steps back from the buffer: the same segments, a few bytes per pair in a checkpoint
instead of ``2 * S * (obs_dim + act_dim)`` floats (or ``2 * S`` frames for a pixel reward
model). The one difference: once the replay ring wraps, a pair whose steps were overwritten is
dropped (SURF would still train on its copy). With the default capacity (``steps``) no step is
ever overwritten.
"""

from __future__ import annotations

import numpy as np

from reedrl.data.replay import ReplayBuffer
from reedrl.errors import ConfigError
from reedrl.utils.rng import require_generator


class UnlabelledPool:
    """FIFO of at most ``capacity`` unlabelled pairs of ``stored_length``-step segments.

    ``starts``: ``(U, 2)`` int64 global start indices, oldest first.
    """

    def __init__(self, capacity: int, stored_length: int, recent_episodes: int = 100) -> None:
        for name, value, least in (("capacity", capacity, 1), ("stored_length", stored_length, 1),
                                   ("recent_episodes", recent_episodes, 0)):  # 0: every stored episode
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
                raise ConfigError(f"UnlabelledPool: {name} must be an integer >= {least}, got {value!r}")
        self.capacity, self.stored_length, self.recent_episodes = int(capacity), int(stored_length), int(recent_episodes)
        self.starts = np.zeros((0, 2), dtype=np.int64)

    def __len__(self) -> int:
        return self.starts.shape[0]

    def draw(self, buffer: ReplayBuffer, count: int, rng: np.random.Generator) -> None:
        """Add ``count`` uniform pairs from ``buffer``'s last ``recent_episodes`` complete
        episodes (the candidates' distribution, :meth:`ReplayBuffer.sample_segments`); the
        oldest pairs leave once ``capacity`` is reached."""
        rng = require_generator(rng, "UnlabelledPool.draw")
        if count <= 0:
            return
        segments = buffer.sample_segments(2 * count, self.stored_length, rng, self.recent_episodes)
        ring = segments.start_indices.astype(np.int64)
        oldest = max(0, buffer.total_added - buffer.capacity)  # global index of ring row ``oldest % capacity``
        global_starts = oldest + (ring - oldest) % buffer.capacity
        pairs = np.stack([global_starts[:count], global_starts[count:]], axis=1)
        self.starts = np.concatenate([self.starts, pairs])[-self.capacity :]

    def segments(self, buffer: ReplayBuffer, frames: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(obs_1, act_1, obs_2, act_2)`` of every pair still fully stored in ``buffer``:
        ``(U, S, obs_dim)`` float32 states (or ``(U, S, C, H, W)`` uint8 frames with
        ``frames=True``) and ``(U, S, act_dim)`` actions. Overwritten pairs are dropped first."""
        self.starts = self.starts[self.starts.min(axis=1) >= buffer.total_added - buffer.capacity]
        steps = np.arange(self.stored_length)
        out: list[np.ndarray] = []
        for side in (0, 1):
            index = (self.starts[:, side, None] + steps) % buffer.capacity  # (U, S)
            if frames:
                if buffer.frames is None:
                    raise ConfigError("UnlabelledPool.segments(frames=True): this replay buffer stores no frames")
                out.append(buffer.frames.frames(index))
            else:
                out.append(buffer.obs[index])
            out.append(buffer.actions[index])
        return out[0], out[1], out[2], out[3]

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, np.ndarray]:
        return {"starts": self.starts.copy()}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        starts = np.asarray(state["starts"], dtype=np.int64)
        if starts.ndim != 2 or starts.shape[1] != 2:
            raise ValueError(f"UnlabelledPool: saved starts must be (U, 2), got {starts.shape}")
        self.starts = starts.copy()
