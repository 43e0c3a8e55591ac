"""The hand-written SPR step (reedrl.reed.spr_grad) against the autograd reference."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from reedrl.errors import ConfigError
from reedrl.reed.config import REEDConfig
from reedrl.reed.losses import contrastive_loss, distillation_loss
from reedrl.reed.spr import ImageSPRHeads, spr_forward
from reedrl.reed.spr_grad import (
    AnalyticSPRStep,
    contrastive_loss_and_grad,
    distillation_loss_and_grad,
)
from reedrl.reed.task import REEDHook
from reedrl.rewards import RewardEnsemble, RewardModelConfig

from .test_task import context, linear_system_buffer

OBS, ACT = 7, 3


def reference_loss(objective: str, pred: torch.Tensor, target: torch.Tensor, temperature: float) -> torch.Tensor:
    if objective == "contrastive":
        return contrastive_loss(pred, target, temperature)
    return distillation_loss(pred, target)


@pytest.mark.parametrize("rows", [1, 2, 12, 64])
@pytest.mark.parametrize("temperature", [0.005, 0.5])
def test_contrastive_loss_and_gradient_equal_autograd(rows, temperature):
    generator = torch.Generator().manual_seed(rows)
    pred = torch.randn(3, rows, 5, generator=generator, requires_grad=True)
    target = torch.randn(3, rows, 5, generator=generator)
    loss = contrastive_loss(pred, target, temperature)
    (expected,) = torch.autograd.grad(loss, pred)
    fast_loss, grad = contrastive_loss_and_grad(pred.detach(), target, temperature)
    torch.testing.assert_close(fast_loss, loss.detach(), rtol=1e-6, atol=1e-5)
    # At tau = 0.005 the logits reach 200: rounding is relative to the largest entry.
    torch.testing.assert_close(grad, expected, rtol=1e-5, atol=1e-5 * float(expected.abs().max()))
    if temperature == 0.005 and rows > 2:
        # The case the clamp exists for: most logits fall 30 below their row's maximum.
        logits = torch.nn.functional.normalize(torch.cat([pred, target], 1), dim=-1)
        logits = logits @ logits.transpose(1, 2) / temperature
        assert (logits < logits.amax(-1, keepdim=True) - 30).float().mean() > 0.3


@pytest.mark.parametrize("rows", [1, 12, 64])
def test_distillation_loss_and_gradient_equal_autograd(rows):
    generator = torch.Generator().manual_seed(rows)
    pred = torch.randn(3, rows, 5, generator=generator, requires_grad=True)
    target = torch.randn(3, rows, 5, generator=generator)
    loss = distillation_loss(pred, target)
    (expected,) = torch.autograd.grad(loss, pred)
    fast_loss, grad = distillation_loss_and_grad(pred.detach(), target)
    torch.testing.assert_close(fast_loss, loss.detach())
    torch.testing.assert_close(grad, expected, rtol=1e-5, atol=1e-7)


def assert_close_to_scale(actual: torch.Tensor, expected: torch.Tensor, rel: float = 1e-4) -> None:
    """Equal up to float rounding relative to the tensor's largest entry (tau = 0.005 makes
    gradients span orders of magnitude)."""
    torch.testing.assert_close(actual, expected, rtol=rel, atol=rel * float(expected.abs().max()) + 1e-8)


def build(objective: str, optimizer: str, hidden_layers: int = 3, slope: float = 0.01) -> REEDHook:
    reward_config = replace(
        RewardModelConfig(), network="saf", hidden_units=48, hidden_layers=hidden_layers, state_embed_size=6,
        action_embed_size=4, negative_slope=slope,
    )
    ensemble = RewardEnsemble(OBS, ACT, reward_config, device="cpu", generator=torch.Generator().manual_seed(0))
    config = REEDConfig(optimizer=optimizer, lr=1e-2 if optimizer == "sgd" else 1e-3, comparison_units=4, gradient="analytic")
    return REEDHook(config, objective, ensemble, torch.Generator().manual_seed(1))


def spr_params(hook: REEDHook) -> list[torch.Tensor]:
    return [p for group in hook.optimizer.param_groups for p in group["params"]]


def random_batch(rows: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    return (
        torch.randn(rows, OBS, generator=generator),
        torch.rand(rows, ACT, generator=generator) * 2 - 1,
        torch.randn(rows, OBS, generator=generator),
    )


def reference_step(hook: REEDHook, batch: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """The autograd step; returns the loss and the gradients it stepped on."""
    pred, target = spr_forward(hook.network, hook.heads, *batch)
    loss = reference_loss(hook.objective, pred, target, hook.config.temperature)
    hook.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    grads = [p.grad.clone() for p in spr_params(hook)]
    hook.optimizer.step()
    return loss.detach(), grads


@pytest.mark.parametrize("objective", ["contrastive", "distillation"])
@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
@pytest.mark.parametrize(("rows", "hidden_layers"), [(2, 3), (12, 3), (12, 1), (96, 2)])
def test_steps_equal_the_autograd_reference(objective, optimizer, rows, hidden_layers):
    reference, fast = build(objective, optimizer, hidden_layers), build(objective, optimizer, hidden_layers)
    assert fast.analytic is not None and fast.analytic.in_place == (optimizer == "sgd")
    generator = torch.Generator().manual_seed(3)
    for _ in range(4):
        batch = random_batch(rows, generator)
        loss, grads = reference_step(reference, batch)
        fast_loss = fast.analytic.step(*batch)
        torch.testing.assert_close(fast_loss, loss, rtol=1e-5, atol=1e-5)
        if optimizer == "adam":  # Adam divides by the gradient's scale: compare the gradients
            for grad, param in zip(grads, spr_params(fast), strict=True):
                assert_close_to_scale(param.grad, grad)
        for expected, param in zip(spr_params(reference), spr_params(fast), strict=True):
            torch.testing.assert_close(param, expected, rtol=1e-4, atol=1e-5)
    # Something was learned: the comparison is not between two untouched networks.
    untouched = build(objective, optimizer, hidden_layers)
    assert any(not torch.allclose(a, b) for a, b in zip(spr_params(untouched), spr_params(fast), strict=True))


def test_a_wrong_term_fails_the_comparison():
    """The comparison can fail: a temperature off by 2% changes the in-place SGD update."""
    reference, fast = build("contrastive", "sgd"), build("contrastive", "sgd")
    fast.analytic.temperature *= 1.02
    batch = random_batch(12, torch.Generator().manual_seed(3))
    reference_step(reference, batch)
    fast.analytic.step(*batch)
    worst = max(float((a.detach() - b.detach()).abs().max()) for a, b in zip(spr_params(reference), spr_params(fast), strict=True))
    assert worst > 1e-4


def test_a_foreign_zero_grad_between_steps_is_harmless():
    """The reward trainer shares the trunk and sets its ``.grad`` to None: the flat buffer's
    views are re-attached at every step."""
    reference, fast = build("contrastive", "adam"), build("contrastive", "adam")
    generator = torch.Generator().manual_seed(4)
    for _ in range(3):
        batch = random_batch(12, generator)
        reference_step(reference, batch)
        fast.analytic.step(*batch)
        fast.optimizer.zero_grad(set_to_none=True)
    for expected, param in zip(spr_params(reference), spr_params(fast), strict=True):
        torch.testing.assert_close(param, expected, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("objective", ["contrastive", "distillation"])
@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_a_reed_update_is_the_same_with_either_gradient(objective, optimizer):
    """The hook end to end (epochs, batches, the trailing batch, held-out metrics)."""
    hooks = {}
    for gradient in ("analytic", "autograd"):
        reward_config = RewardModelConfig(network="saf", hidden_units=32, state_embed_size=6, action_embed_size=3)
        ensemble = RewardEnsemble(4, 2, reward_config, device="cpu", generator=torch.Generator().manual_seed(0))
        config = REEDConfig(epochs=2, batch_size=12, optimizer=optimizer, lr=1e-3, comparison_units=4, gradient=gradient)
        hook = REEDHook(config, objective, ensemble, torch.Generator().manual_seed(1))
        assert (hook.analytic is not None) == (gradient == "analytic")
        hooks[gradient] = (hook, hook.before_reward_update(context(linear_system_buffer(steps=300), ensemble)))
    (fast, fast_metrics), (reference, metrics) = hooks["analytic"], hooks["autograd"]
    assert fast_metrics["reed/steps"] == metrics["reed/steps"] > 0
    for key in ("reed/train_loss", "reed/holdout_loss", "reed/holdout_top1"):
        assert fast_metrics[key] == pytest.approx(metrics[key], rel=1e-3, abs=1e-4), key
    for expected, param in zip(reference.network.parameters(), fast.network.parameters(), strict=True):
        torch.testing.assert_close(param, expected, rtol=1e-3, atol=1e-4)


def test_steps_not_covered_use_autograd():
    hook = build("contrastive", "sgd", slope=0.0)
    assert hook.analytic is None  # ReLU: the output's sign no longer gives the gradient
    hook = build("contrastive", "sgd")
    image_heads = ImageSPRHeads(3, 48, 6, prediction_head=False, generator=torch.Generator().manual_seed(0))
    assert AnalyticSPRStep.create(hook.network, image_heads, "contrastive", 0.005, hook.optimizer) is None
    other = torch.optim.SGD(list(hook.network.parameters()), lr=0.1)  # includes the reward head
    with pytest.raises(ValueError, match="exactly the SPR parameters"):
        AnalyticSPRStep.create(hook.network, hook.heads, "contrastive", 0.005, other)


def test_momentum_sgd_is_not_updated_in_place():
    hook = build("contrastive", "sgd")
    params = spr_params(hook)
    step = AnalyticSPRStep.create(hook.network, hook.heads, "contrastive", 0.005, torch.optim.SGD(params, lr=0.1, momentum=0.9))
    assert step is not None and not step.in_place


def test_gradient_field_names_the_choices():
    with pytest.raises(ConfigError, match="reed.gradient.*analytic, autograd"):
        REEDConfig(gradient="numeric")


def test_fast_and_reference_hooks_draw_the_same_permutations():
    """Both paths consume the context's generator identically (the epoch order), so swapping
    the gradient never changes which rows a later draw of the run sees."""
    draws = []
    for gradient in ("analytic", "autograd"):
        reward_config = RewardModelConfig(network="saf", hidden_units=16, state_embed_size=4, action_embed_size=2)
        ensemble = RewardEnsemble(4, 2, reward_config, device="cpu", generator=torch.Generator().manual_seed(0))
        hook = REEDHook(REEDConfig(epochs=2, comparison_units=3, gradient=gradient), "contrastive", ensemble, torch.Generator().manual_seed(1))
        ctx = context(linear_system_buffer(steps=200), ensemble)
        hook.before_reward_update(ctx)
        draws.append(ctx.rng.integers(0, 2**31, size=4))
    np.testing.assert_array_equal(draws[0], draws[1])
