"""REED's two self-supervised temporal-consistency losses (paper Sec. 4.1, Eqs. 4-5).

Both are pure functions of ``pred`` (the predicted projection y_hat_{t+1}) and ``target``
(the projected true next-state embedding y_{t+1}); ``target`` is always detached here (the
paper's sg(.)), whatever the caller passed.

Shapes: ``(N, D)`` gives the batch mean; ``(E, N, D)`` (E ensemble members, each with its own
SPR network) gives the sum over members of each member's batch mean, so one backward trains
every member as if each had its own optimiser step on its own loss.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from reedrl.errors import ConfigError

_EPS = 1e-8
"""Norm floor of the cosine similarity (torch's ``cosine_similarity`` default)."""
_EXP_FLOOR = 30.0
"""Shifted logits below -30 contribute < 2N e^-30 relative to a sum >= 1: far below fp32 eps."""


def distillation_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """SimSiam loss L^SS = -cos(y_hat, sg(y)) (paper Eq. 4), a scalar in [-1, 1] per member.

    pred, target ``(N, D)`` -> mean over i of ``-cos(pred_i, target_i)``;
    ``(E, N, D)`` -> sum over members of that mean.
    """
    pred3, target3 = _as_members(pred, target)
    cosine = F.cosine_similarity(pred3, target3.detach(), dim=-1, eps=_EPS)  # (E, N)
    return -cosine.mean(dim=-1).sum()


def contrastive_loss(
    pred: torch.Tensor, target: torch.Tensor, temperature: float = 0.005
) -> torch.Tensor:
    """SimCLR NT-Xent loss L^C (paper Eq. 5) over the 2N vectors ``{pred_i} + {sg(target_i)}``.

    With v = the 2N L2-normalised vectors and s_jk = cos(v_j, v_k) / temperature, anchor j's
    positive is its partner (pred_i <-> target_i) and the loss is the mean over all 2N anchors
    of ``-s_j,pos(j) + logsumexp_{k != j} s_jk`` (self-similarity excluded, every other vector
    a negative). ``(E, N, D)`` -> sum over members of each member's mean.

    temperature: tau > 0. The paper's text says 0.005 (the default); ml-reed's task configs
    use 0.5 (DMC) and 0.1 (MetaWorld) (SPEC.md "REED").
    """
    try:
        tau = float(temperature)
    except (TypeError, ValueError):
        tau = float("nan")
    if not (tau > 0 and tau != float("inf")):
        raise ConfigError(f"reed.temperature: must be a finite number > 0, got {temperature!r}")
    pred3, target3 = _as_members(pred, target)
    num, rows, _ = pred3.shape
    vectors = F.normalize(torch.cat([pred3, target3.detach()], dim=1), dim=-1, eps=_EPS)
    logits = torch.bmm(vectors, vectors.transpose(1, 2)) / tau  # (E, 2N, 2N)
    self_mask = torch.eye(2 * rows, dtype=torch.bool, device=logits.device)
    partner = torch.cat([torch.arange(rows, 2 * rows), torch.arange(rows)]).to(logits.device)
    positive = logits.gather(-1, partner.view(1, -1, 1).expand(num, -1, 1)).squeeze(-1)
    # logsumexp over k != j, shifted by the row max so exp(cos / 0.005) (up to e^200) stays
    # finite. Terms below e^-_EXP_FLOOR of the max cannot change the fp32 sum (>= 1), and
    # clamping them keeps exp off its very slow underflow path (40x at tau = 0.005 on CPU).
    others = logits.masked_fill(self_mask, float("-inf"))
    row_max = others.amax(dim=-1, keepdim=True).detach()
    weights = (others - row_max).clamp(min=-_EXP_FLOOR).exp().masked_fill(self_mask, 0.0)
    per_anchor = row_max.squeeze(-1) + weights.sum(dim=-1).log() - positive  # (E, 2N)
    return per_anchor.mean(dim=-1).sum()


def _as_members(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Check matching ``(N, D)`` / ``(E, N, D)`` shapes; return both as ``(E, N, D)``."""
    if pred.shape != target.shape:
        raise ConfigError(
            f"pred/target: shapes differ, {tuple(pred.shape)} vs {tuple(target.shape)}"
        )
    if pred.dim() not in (2, 3) or pred.shape[-2] < 1:
        raise ConfigError(f"pred: expected (N, D) or (E, N, D) with N >= 1, got {tuple(pred.shape)}")
    if pred.dim() == 2:
        return pred.unsqueeze(0), target.unsqueeze(0)
    return pred, target


def top1_accuracy(pred: torch.Tensor, target: torch.Tensor) -> float:
    """Share of rows whose own target is the nearest (cosine) of the batch's targets to its
    prediction: ``argmax_j cos(pred_i, target_j) == i``, averaged over rows and members.

    A quality figure of either objective that, unlike the NT-Xent loss, does not grow with the
    batch size at equal quality: chance is 1/N, a collapsed encoder (all embeddings equal) scores
    1/N (ties go to the first row), a perfect predictor 1. ``(N, D)`` or ``(E, N, D)``.
    """
    pred3, target3 = _as_members(pred, target)
    similarity = torch.bmm(F.normalize(pred3, dim=-1, eps=_EPS), F.normalize(target3, dim=-1, eps=_EPS).transpose(1, 2))
    rows = torch.arange(pred3.shape[1], device=pred3.device)
    return float((similarity.argmax(dim=-1) == rows).float().mean())
