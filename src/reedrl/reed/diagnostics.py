"""Representation-collapse diagnostics for REED's state encoder.

SPEC.md "REED", known failure: distillation REED collapses on state-space MetaWorld (the
state encoder becomes constant, so -cos(pred, target) reaches -1 trivially). These pure
functions measure it: the spread of embeddings across a batch, and how alike the
embeddings of consecutive states are.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from reedrl.errors import ConfigError
from reedrl.rewards.saf import SAFRewardNetwork

EMBEDDING_STD_KEY = "reed/embedding_std"
CONSECUTIVE_COSINE_KEY = "reed/consecutive_cosine"


def embedding_std(z: torch.Tensor) -> float:
    """Mean over dimensions (and members) of the per-dimension std across the batch.

    z ``(N, D)`` or ``(E, N, D)``; population std (N = 1 gives 0, not NaN). ~0 = collapsed.
    """
    if z.dim() not in (2, 3):
        raise ConfigError(f"z: expected (N, D) or (E, N, D), got {tuple(z.shape)}")
    return float(z.detach().float().std(dim=-2, correction=0).mean())


def consecutive_cosine(z_t: torch.Tensor, z_next: torch.Tensor) -> float:
    """Mean cosine similarity of row-paired embeddings ``z_t[i]``, ``z_next[i]``.

    z_t, z_next ``(N, D)`` or ``(E, N, D)`` of the same shape. 1 for a constant encoder.
    """
    if z_t.shape != z_next.shape or z_t.dim() not in (2, 3):
        raise ConfigError(
            f"z_t/z_next: need equal (N, D) or (E, N, D) shapes, got "
            f"{tuple(z_t.shape)} and {tuple(z_next.shape)}"
        )
    return float(F.cosine_similarity(z_t.detach().float(), z_next.detach().float(), dim=-1).mean())


def collapse_metrics(
    network: SAFRewardNetwork, obs: torch.Tensor, next_obs: torch.Tensor
) -> dict[str, float]:
    """``reed/embedding_std`` and ``reed/consecutive_cosine`` of the SAF state encoder, no grad.

    obs, next_obs ``(N, obs_dim)`` (shown to every member) or ``(E, N, obs_dim)``; with the
    conv state encoder, frames ``(N, C, H, W)`` or ``(E, N, C, H, W)``.
    """
    num = network.num_members
    with torch.no_grad():
        z_t, z_next = (
            network.encode_state(x.unsqueeze(0).expand(num, -1, -1) if x.dim() == 2 else x)
            for x in (obs, next_obs)
        )
    return {
        EMBEDDING_STD_KEY: embedding_std(z_t),
        CONSECUTIVE_COSINE_KEY: consecutive_cosine(z_t, z_next),
    }


def is_collapsed(metrics: dict[str, float], std_threshold: float = 1e-3) -> bool:
    """True when the embedding std (``reed/embedding_std``) is below ``std_threshold``."""
    if EMBEDDING_STD_KEY not in metrics:
        raise ConfigError(f"metrics: missing {EMBEDDING_STD_KEY!r} (use collapse_metrics)")
    return metrics[EMBEDDING_STD_KEY] < std_threshold
