import math

import numpy as np
import pytest
import torch

from reedrl.rewards import bradley_terry_loss
from reedrl.rewards.losses import preference_accuracy_counts


def _hand_loss(r1: np.ndarray, r2: np.ndarray, y: np.ndarray, margin: float = 0.0) -> float:
    """sum over members of mean over pairs of -[y' log p1 + (1 - y') log p2], p = softmax([R1, R2])."""
    total = 0.0
    for e in range(r1.shape[0]):
        member = 0.0
        for b in range(r1.shape[1]):
            target = y[b] * (1 - 2 * margin) + margin
            z = math.exp(r1[e, b]) + math.exp(r2[e, b])
            p1, p2 = math.exp(r1[e, b]) / z, math.exp(r2[e, b]) / z
            member += -(target * math.log(p1) + (1 - target) * math.log(p2))
        total += member / r1.shape[1]
    return total


def test_hard_and_equal_labels_match_hand_computation() -> None:
    r1 = np.array([[1.0, -0.5, 2.0, 0.0], [0.3, 0.3, -1.0, 4.0]])
    r2 = np.array([[0.0, 0.5, -1.0, 0.0], [1.3, -0.2, 0.5, -2.0]])
    y = np.array([1.0, 0.0, 0.5, 1.0])
    loss, metrics = bradley_terry_loss(torch.tensor(r1), torch.tensor(r2), torch.tensor(y))
    assert loss.item() == pytest.approx(_hand_loss(r1, r2, y), rel=1e-10)
    assert metrics["loss"].item() == pytest.approx(loss.item())
    # A single pair with equal label and equal returns: -log(1/2) for each of the 2 members.
    loss_eq, _ = bradley_terry_loss(torch.zeros(2, 1), torch.zeros(2, 1), torch.tensor([0.5]))
    assert loss_eq.item() == pytest.approx(2 * math.log(2.0))


def test_loss_is_summed_over_members() -> None:
    rng = np.random.default_rng(0)
    r1, r2 = rng.normal(size=(3, 5)), rng.normal(size=(3, 5))
    y = np.array([1.0, 0.0, 0.5, 0.0, 1.0])
    total, _ = bradley_terry_loss(torch.tensor(r1), torch.tensor(r2), torch.tensor(y))
    singles = [
        bradley_terry_loss(
            torch.tensor(r1[e : e + 1]), torch.tensor(r2[e : e + 1]), torch.tensor(y)
        )[0].item()
        for e in range(3)
    ]
    assert total.item() == pytest.approx(sum(singles), rel=1e-12)


def test_label_margin_smooths_targets() -> None:
    r1, r2 = np.array([[2.0, -1.0]]), np.array([[0.0, 0.5]])
    y = np.array([1.0, 0.0])
    loss, _ = bradley_terry_loss(
        torch.tensor(r1), torch.tensor(r2), torch.tensor(y), label_margin=0.1
    )
    assert loss.item() == pytest.approx(_hand_loss(r1, r2, y, margin=0.1), rel=1e-10)
    plain, _ = bradley_terry_loss(torch.tensor(r1), torch.tensor(r2), torch.tensor(y))
    assert loss.item() > plain.item()  # both pairs are ranked right, smoothing costs confidence


def test_per_member_labels() -> None:
    r1, r2 = torch.tensor([[1.0, 0.0], [0.0, 2.0]]), torch.tensor([[0.0, 1.0], [1.0, 0.0]])
    labels = torch.tensor([[1.0, 0.0], [0.0, 1.0]])  # each member its own (correct) labels
    loss, metrics = bradley_terry_loss(r1, r2, labels)
    assert metrics["accuracy"].item() == 1.0
    assert loss.item() == pytest.approx(
        _hand_loss(r1[:1].numpy(), r2[:1].numpy(), labels[0].numpy())
        + _hand_loss(r1[1:].numpy(), r2[1:].numpy(), labels[1].numpy())
    )


def test_gradient_step_raises_preferred_return() -> None:
    r1 = torch.tensor([[0.2, -0.3]], requires_grad=True)
    r2 = torch.tensor([[0.1, 0.4]], requires_grad=True)
    labels = torch.tensor([1.0, 0.0])  # first wins in pair 0, second wins in pair 1
    loss, _ = bradley_terry_loss(r1, r2, labels)
    loss.backward()
    with torch.no_grad():
        new_r1, new_r2 = r1 - 0.1 * r1.grad, r2 - 0.1 * r2.grad
    assert new_r1[0, 0] > r1[0, 0] and new_r2[0, 0] < r2[0, 0]
    assert new_r2[0, 1] > r2[0, 1] and new_r1[0, 1] < r1[0, 1]
    # dL/dR1 = (sigmoid(R1 - R2) - y) / B for one member
    expected = (torch.sigmoid(r1 - r2) - labels) / 2
    torch.testing.assert_close(r1.grad, expected.detach())


def test_accuracy_counts_only_decisive_labels() -> None:
    r1 = torch.tensor([[1.0, 0.0, 5.0, 1.0], [0.0, 1.0, 5.0, 1.0]])
    r2 = torch.tensor([[0.0, 1.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0]])
    labels = torch.tensor([1.0, 0.0, 0.5, 1.0])  # pair 2 is equal (ignored), pair 3 a tie (wrong)
    _, metrics = bradley_terry_loss(r1, r2, labels)
    # member 0: pairs 0, 1 right, pair 3 tie -> 2/3; member 1: both wrong, tie -> 0/3
    torch.testing.assert_close(metrics["correct"], torch.tensor([2.0, 0.0]))
    torch.testing.assert_close(metrics["decisive"], torch.tensor([3.0, 3.0]))
    assert metrics["accuracy"].item() == pytest.approx((2 / 3 + 0) / 2)
    correct, decisive = preference_accuracy_counts(r1, r2, torch.full((4,), 0.5))
    assert decisive.sum().item() == 0 and correct.sum().item() == 0
