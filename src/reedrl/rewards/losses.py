"""Preference losses: pure functions of predicted segment returns and labels."""

from __future__ import annotations

import torch
from torch.nn import functional as F


def bradley_terry_loss(
    returns_1: torch.Tensor,
    returns_2: torch.Tensor,
    labels: torch.Tensor,
    label_margin: float = 0.0,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Bradley-Terry cross-entropy on summed segment rewards, one loss per ensemble member.

    P_e(sigma1 > sigma2) = exp(R1) / (exp(R1) + exp(R2)) = sigmoid(R1 - R2) for member e;
    loss = sum_e mean_b CE(softmax([R1, R2]), [y', 1 - y']) with y' = y (1 - 2m) + m
    (``label_margin`` m, B-Pref's label smoothing; SPEC.md "Reward model").

    returns_1, returns_2: ``(E, B)`` predicted returns of the first / second segments.
    labels: ``(B,)`` shared by every member, or ``(E, B)`` when members see different pairs;
        1.0 = first preferred, 0.0 = second preferred, 0.5 = equal (soft target).
    Returns the loss (scalar, summed over members so each member gets its own gradient) and
    detached metrics: ``loss`` (the same scalar), ``accuracy`` (mean over members of the
    fraction of non-equal labels whose preferred segment the member ranks higher; nan when
    there are none), ``correct`` ``(E,)`` and ``decisive`` ``(E,)`` counts (so callers can
    pool accuracy over batches).
    """
    assert returns_1.dim() == 2 and returns_1.shape == returns_2.shape, (
        tuple(returns_1.shape),
        tuple(returns_2.shape),
    )
    assert labels.shape in (returns_1.shape, returns_1.shape[1:]), (
        tuple(labels.shape),
        tuple(returns_1.shape),
    )
    target = labels.to(returns_1.dtype).expand_as(returns_1)
    if label_margin:
        target = target * (1.0 - 2.0 * label_margin) + label_margin
    # The two-way softmax cross-entropy equals the logistic loss on R1 - R2 (the logit of
    # P(first)); the fused kernel is numerically stable for large return gaps.
    logits = returns_1 - returns_2
    loss = F.binary_cross_entropy_with_logits(logits, target, reduction="none").mean(dim=1).sum()
    correct, decisive = preference_accuracy_counts(returns_1.detach(), returns_2.detach(), labels)
    metrics = {
        "loss": loss.detach(),
        "accuracy": (correct / decisive).mean(),
        "correct": correct,
        "decisive": decisive,
    }
    return loss, metrics


@torch.no_grad()
def preference_accuracy_counts(
    returns_1: torch.Tensor, returns_2: torch.Tensor, labels: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-member counts ``(correct (E,), decisive (E,))`` as floats.

    Only non-equal labels (y != 0.5) count; a member is correct when it ranks the labelled
    winner strictly higher (a tie counts as wrong).
    """
    labels = labels.expand_as(returns_1)
    decisive = labels != 0.5
    first_wins = returns_1 > returns_2
    second_wins = returns_1 < returns_2
    correct = decisive & torch.where(labels > 0.5, first_wins, second_wins)
    return correct.sum(dim=1, dtype=returns_1.dtype), decisive.sum(dim=1, dtype=returns_1.dtype)
