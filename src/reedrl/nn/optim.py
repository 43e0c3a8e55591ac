"""Optimiser construction shared by every learner (SAC, PPO, the reward trainer, REED).

torch's default Adam and SGD on the CPU are the ``for-loop`` implementations: a handful of
small kernels per parameter tensor, each allocating temporaries. For the project's networks
(tens of tensors of ~65k floats) that is most of an optimiser step; ``fused`` (one kernel over
all tensors, CPU since torch 2.4) runs the same update 3-4x faster, ``foreach`` about 1.3x.
The algorithm is the same (torch's own tests hold the implementations equal up to float
rounding; ``tests/nn/test_optim.py`` checks it on our shapes), so this is not a
hyper-parameter: the fastest available implementation is always used, and
``implementation="for-loop"`` gives torch's reference one for comparisons.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Literal

import torch

Implementation = Literal["fastest", "foreach", "for-loop"]
IMPLEMENTATIONS: tuple[str, ...] = ("fastest", "foreach", "for-loop")


def _flags(implementation: str) -> list[dict[str, bool]]:
    """Keyword sets to try in order: fused first for ``fastest``, ``foreach`` as the fallback
    where torch has no fused kernel for the device or dtype (torch < 2.4 on the CPU)."""
    if implementation == "fastest":
        return [{"fused": True}, {"foreach": True}]
    if implementation == "foreach":
        return [{"foreach": True}]
    if implementation == "for-loop":
        return [{"foreach": False}]
    raise ValueError(f"optimiser implementation must be one of {', '.join(IMPLEMENTATIONS)}, got {implementation!r}")


def adam(
    params: Iterable[torch.Tensor],
    *,
    lr: float,
    betas: tuple[float, float] = (0.9, 0.999),
    eps: float = 1e-8,
    weight_decay: float = 0.0,
    implementation: Implementation = "fastest",
) -> torch.optim.Adam:
    """``torch.optim.Adam`` (L2 ``weight_decay`` added to the gradient, as torch's Adam) with
    the given implementation; defaults are torch's."""
    params = list(params)
    options = _flags(implementation)
    for i, flags in enumerate(options):
        try:
            return torch.optim.Adam(params, lr=lr, betas=betas, eps=eps, weight_decay=weight_decay, **flags)
        except (RuntimeError, ValueError, TypeError):
            if i == len(options) - 1:
                raise
    raise AssertionError("unreachable")


def sgd(params: Iterable[torch.Tensor], *, lr: float, implementation: Implementation = "fastest") -> torch.optim.SGD:
    """Plain ``torch.optim.SGD`` (no momentum) with the given implementation."""
    params = list(params)
    options = _flags(implementation)
    for i, flags in enumerate(options):
        try:
            return torch.optim.SGD(params, lr=lr, **flags)
        except (RuntimeError, ValueError, TypeError):
            if i == len(options) - 1:
                raise
    raise AssertionError("unreachable")


def clip_grad_norm_(params: list[torch.Tensor], max_norm: float) -> torch.Tensor:
    """``torch.nn.utils.clip_grad_norm_`` with ``foreach`` kernels (torch's default on the CPU
    is the per-tensor loop): the same global L2 norm and scaling."""
    try:
        return torch.nn.utils.clip_grad_norm_(params, max_norm, foreach=True)
    except RuntimeError:
        return torch.nn.utils.clip_grad_norm_(params, max_norm)
