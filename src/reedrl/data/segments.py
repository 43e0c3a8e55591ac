"""Pairs of trajectory segments: what query samplers choose from and teachers label."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Segments:
    """``N`` segments of ``l`` consecutive steps.

    obs: ``(N, l, obs_dim)`` float32; actions: ``(N, l, act_dim)`` float32;
    true_rewards: ``(N, l)`` float32 ground-truth per-step rewards (teachers need them);
    start_indices: ``(N,)`` int64 replay-buffer index of each segment's first step;
    frames: ``(N, l, C, H, W)`` uint8 frame of each step's observation, when the buffer renders
    them (a pixel reward model scores these instead of ``obs``), else None.
    """

    obs: np.ndarray
    actions: np.ndarray
    true_rewards: np.ndarray
    start_indices: np.ndarray
    frames: np.ndarray | None = None

    def __post_init__(self) -> None:
        n, length = self.obs.shape[:2]
        assert self.actions.shape[:2] == (n, length), (self.obs.shape, self.actions.shape)
        assert self.true_rewards.shape == (n, length), self.true_rewards.shape
        assert self.start_indices.shape == (n,), self.start_indices.shape
        if self.frames is not None:
            assert self.frames.shape[:2] == (n, length) and self.frames.ndim == 5, self.frames.shape

    def __len__(self) -> int:
        return self.obs.shape[0]

    @property
    def length(self) -> int:
        return self.obs.shape[1]

    def subset(self, index: np.ndarray) -> Segments:
        frames = None if self.frames is None else self.frames[index]
        return Segments(self.obs[index], self.actions[index], self.true_rewards[index], self.start_indices[index], frames)


@dataclass(frozen=True)
class SegmentPairs:
    """``C`` candidate queries: ``first[i]`` is compared with ``second[i]``."""

    first: Segments
    second: Segments

    def __post_init__(self) -> None:
        assert len(self.first) == len(self.second), (len(self.first), len(self.second))

    def __len__(self) -> int:
        return len(self.first)

    def subset(self, index: np.ndarray) -> SegmentPairs:
        return SegmentPairs(self.first.subset(index), self.second.subset(index))
