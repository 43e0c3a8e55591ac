"""A minibatch of transitions as torch tensors, the unit SAC and the reward bonus consume."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class TransitionBatch:
    """obs/next_obs ``(B, obs_dim)``, actions ``(B, act_dim)``, rewards ``(B, 1)`` (the reward
    the agent trains on: ground truth for SAC, r_hat for PEBBLE), not_terminated ``(B, 1)``
    (0 only at true terminal states; time-limit truncation bootstraps, SPEC.md)."""

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    next_obs: torch.Tensor
    not_terminated: torch.Tensor

    @classmethod
    def from_numpy(
        cls,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        not_terminated: np.ndarray,
        device: torch.device,
    ) -> TransitionBatch:
        def t(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(x, dtype=torch.float32, device=device)

        return cls(t(obs), t(actions), t(rewards).reshape(-1, 1), t(next_obs), t(not_terminated).reshape(-1, 1))
