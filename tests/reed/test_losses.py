import math

import pytest
import torch

from reedrl.errors import ConfigError
from reedrl.reed import contrastive_loss, distillation_loss


def _pair(seed: int, *shape: int) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, generator=g), torch.randn(*shape, generator=g)


def _cos(u: torch.Tensor, v: torch.Tensor) -> float:
    return float(u @ v) / (math.sqrt(float(u @ u)) * math.sqrt(float(v @ v)))


def _nt_xent_by_loops(pred: torch.Tensor, target: torch.Tensor, tau: float) -> float:
    """SimCLR NT-Xent written out anchor by anchor, with plain floats."""
    vectors = [*pred, *target]
    n = pred.shape[0]
    total = 0.0
    for j in range(2 * n):
        partner = j + n if j < n else j - n
        denominator = sum(
            math.exp(_cos(vectors[j], vectors[k]) / tau) for k in range(2 * n) if k != j
        )
        total += -math.log(math.exp(_cos(vectors[j], vectors[partner]) / tau) / denominator)
    return total / (2 * n)


def test_distillation_matches_explicit_negative_cosine() -> None:
    pred, target = _pair(0, 6, 5)
    expected = -sum(_cos(pred[i], target[i]) for i in range(6)) / 6
    assert float(distillation_loss(pred, target)) == pytest.approx(expected, abs=1e-6)
    # Identical directions give -1, opposite ones +1, whatever the lengths.
    assert float(distillation_loss(pred, 3.0 * pred)) == pytest.approx(-1.0, abs=1e-6)
    assert float(distillation_loss(pred, -0.5 * pred)) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("tau", [0.005, 0.1, 1.0])
def test_contrastive_matches_loop_nt_xent(tau: float) -> None:
    pred, target = _pair(1, 5, 3)
    pred, target = pred.double(), target.double()  # exp(cos / 0.005) needs float64 in the loop
    assert float(contrastive_loss(pred, target, temperature=tau)) == pytest.approx(
        _nt_xent_by_loops(pred, target, tau), rel=1e-6, abs=1e-6
    )


def test_contrastive_two_sample_hand_computed() -> None:
    # pred = (e1, e2), target = (e1, -e2): the four unit vectors have cosines
    # p1.p2 = 0, p1.t1 = 1, p1.t2 = 0, p2.t1 = 0, p2.t2 = -1, t1.t2 = 0.
    pred = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    target = torch.tensor([[1.0, 0.0], [0.0, -1.0]])
    tau = 0.5
    e = math.exp
    # anchor p1: positive t1 (cos 1); others p2 (0), t2 (0)
    a_p1 = -(1 / tau) + math.log(e(0) + e(1 / tau) + e(0))
    # anchor p2: positive t2 (cos -1); others p1 (0), t1 (0)
    a_p2 = (1 / tau) + math.log(e(0) + e(0) + e(-1 / tau))
    # t1 mirrors p1 (positive p1, cos 1; others p2 0, t2 0); t2 mirrors p2.
    expected = (a_p1 + a_p2 + a_p1 + a_p2) / 4
    assert float(contrastive_loss(pred, target, temperature=tau)) == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("loss", [distillation_loss, contrastive_loss])
def test_member_dimension_sums_per_member_losses(loss) -> None:
    pred, target = _pair(2, 3, 8, 4)
    expected = sum(float(loss(pred[e], target[e])) for e in range(3))
    assert float(loss(pred, target)) == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("loss", [distillation_loss, contrastive_loss])
def test_gradient_reaches_pred_but_not_target(loss) -> None:
    pred, target = _pair(3, 2, 6, 4)
    pred.requires_grad_(True)
    target.requires_grad_(True)
    loss(pred, target).backward()
    assert target.grad is None or torch.count_nonzero(target.grad) == 0
    assert pred.grad is not None and float(pred.grad.abs().sum()) > 1e-4


def test_contrastive_is_finite_at_paper_temperature() -> None:
    pred, target = _pair(4, 16, 5)
    pred.requires_grad_(True)
    value = contrastive_loss(pred, target.clone(), temperature=0.005)
    value.backward()
    assert torch.isfinite(value) and torch.isfinite(pred.grad).all()
    # Perfect, well separated positives (orthogonal rows): the loss goes to 0.
    eye = torch.eye(4)
    assert float(contrastive_loss(eye, eye, temperature=0.005)) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("tau", [0.0, -0.1, float("nan"), float("inf")])
def test_bad_temperature_raises(tau: float) -> None:
    pred, target = _pair(5, 4, 3)
    with pytest.raises(ConfigError, match="temperature"):
        contrastive_loss(pred, target, temperature=tau)


@pytest.mark.parametrize("loss", [distillation_loss, contrastive_loss])
def test_shape_mismatch_raises(loss) -> None:
    with pytest.raises(ConfigError, match="pred"):
        loss(torch.zeros(4, 3), torch.zeros(4, 2))
    with pytest.raises(ConfigError, match="pred"):
        loss(torch.zeros(3), torch.zeros(3))
