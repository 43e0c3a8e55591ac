"""The PPO minibatch loss with its gradient written by hand: the agent's fast path.

At the paper's sizes (3 x 256 tanh trunks, minibatch 128) a PPO minibatch is mostly
per-operation overhead: autograd records ~100 nodes for the loss of
:func:`reedrl.agents.ppo.ppo_loss` and replays them one by one, with a temporary for each. The
same gradient, derived by hand for :class:`~reedrl.agents.ppo_policy.StackedGaussianActorCritic`
with the diagonal Gaussian, takes about 40 kernels (the 8 forward and backward matmuls among
them) and no graph, and writes every gradient straight into one flat buffer, so the global norm
clip is two kernels instead of one norm per tensor. ``ppo_loss`` + ``backward`` stays the
reference: ``tests/agents/test_ppo_grad.py`` holds the two equal up to float rounding, and
``PPOConfig.gradient = "autograd"`` (or gSDE, whose state-dependent std this module does not
cover) uses it.

The derivation, per sample i of B, with ``rho = exp(log_prob - old_log_prob)`` and
normalised advantages A:

- surrogate ``-mean(min(rho A, clamp(rho) A))``: its gradient in ``rho`` is ``-A / B`` where
  the unclipped term is the minimum (inside the clip range the two are equal and split the
  gradient in halves that add up to the same), 0 where the clipped one is; times ``rho`` in
  ``log_prob``;
- ``log_prob = -z.z / 2 - sum(log_std) - A log(2 pi) / 2`` with ``z = (a - mean) / std``:
  ``d/dmean = z / std``, ``d/dlog_std = z^2 - 1``; the entropy term adds ``-ent_coef`` to each
  ``log_std`` entry;
- value loss ``vf_coef * mean((V - R)^2)``: ``d/dV = 2 vf_coef (V - R) / B``;
- heads and trunks: the chain rule through each Linear (``x^T g`` for the weight, the column
  sum for the bias, ``g W^T`` for the input) and each tanh (``g (1 - h^2)``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from reedrl.agents.ppo_policy import StackedGaussianActorCritic

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def normalized_advantages(advantages: torch.Tensor, normalize: bool) -> torch.Tensor:
    """The minibatch's advantages, standardised when ``normalize`` (SB3 ``normalize_advantage``);
    SB3 skips a single-sample minibatch, whose std is undefined."""
    if normalize and advantages.numel() > 1:
        return (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    return advantages


def minibatch_metrics(
    loss: torch.Tensor,
    policy_loss: torch.Tensor,
    value_loss: torch.Tensor,
    entropy: torch.Tensor,
    log_ratio: torch.Tensor,
    ratio: torch.Tensor,
    clip: float,
) -> dict[str, torch.Tensor]:
    """A PPO minibatch's logged metrics, detached (both gradients log the same six)."""
    with torch.no_grad():
        return {
            "train/loss": loss.detach(),
            "train/policy_loss": policy_loss.detach(),
            "train/value_loss": value_loss.detach(),
            "train/entropy": entropy.detach(),
            # SB3 2.x's low-variance estimator of KL(old || new), (rho - 1) - log rho, always
            # >= 0; B-Pref's older fork logs mean(old - new) instead.
            "train/approx_kl": ((ratio - 1) - log_ratio).mean(),
            "train/clip_fraction": ((ratio - 1).abs() > clip).float().mean(),
        }


class AnalyticPPOGradient:
    """Loss, metrics and gradient of one PPO minibatch for ``policy`` (diagonal Gaussian).

    Owns one flat buffer that every parameter's ``.grad`` views; :meth:`loss_and_grad`
    overwrites it (no ``zero_grad`` needed) and :meth:`clip_grad_norm_` scales it in place, so
    the optimiser steps on it as on autograd's gradients.
    """

    def __init__(self, policy: StackedGaussianActorCritic) -> None:
        if policy.use_sde:
            raise ValueError("AnalyticPPOGradient covers the diagonal Gaussian only; with gSDE use autograd")
        self.policy = policy
        self.params = list(policy.parameters())
        first = self.params[0]
        self.flat = torch.zeros(sum(p.numel() for p in self.params), dtype=first.dtype, device=first.device)
        self.grads: dict[int, torch.Tensor] = {}
        offset = 0
        for p in self.params:
            self.grads[id(p)] = self.flat[offset : offset + p.numel()].view_as(p)
            offset += p.numel()

    def _grad(self, param: torch.Tensor) -> torch.Tensor:
        return self.grads[id(param)]

    @torch.no_grad()
    def loss_and_grad(
        self,
        obs: torch.Tensor,
        raw_actions: torch.Tensor,
        old_log_probs: torch.Tensor,
        advantages: torch.Tensor,
        returns: torch.Tensor,
        clip: float,
        *,
        vf_coef: float,
        ent_coef: float,
        normalize_advantage: bool,
    ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """As :func:`reedrl.agents.ppo.ppo_loss` (same arguments, the same loss and metrics),
        and the loss's gradient written to every parameter's ``.grad``."""
        policy = self.policy
        for p in self.params:  # reattach: a zero_grad(set_to_none=True) elsewhere drops them
            p.grad = self.grads[id(p)]
        linears = policy._linears()
        batch, act_dim = raw_actions.shape
        # Forward, keeping each layer's input (the first, obs, shared by both trunks).
        hidden = [obs.unsqueeze(0).expand(2, -1, -1)]
        for layer in linears:
            hidden.append(torch.baddbmm(layer.bias, hidden[-1], layer.weight).tanh_())
        latent = hidden[-1]
        action_net, value_net, log_std = policy.action_net, policy.value_net, policy.log_std
        mean = torch.addmm(action_net.bias, latent[0], action_net.weight.T)
        value = torch.addmv(value_net.bias, latent[1], value_net.weight[0])
        inv_std = torch.exp(-log_std)
        z = (raw_actions - mean) * inv_std
        z_squared = z.square()
        log_std_sum = log_std.sum()
        log_prob = z_squared.sum(-1).mul_(-0.5).sub_(log_std_sum + act_dim * _HALF_LOG_2PI)
        advantages = normalized_advantages(advantages, normalize_advantage)
        log_ratio = log_prob - old_log_probs
        ratio = log_ratio.exp()
        unclipped = ratio * advantages
        clipped = ratio.clamp(1.0 - clip, 1.0 + clip) * advantages
        policy_loss = -torch.minimum(unclipped, clipped).mean()
        value_error = value - returns
        value_loss = value_error.square().mean()
        entropy = log_std_sum + act_dim * (0.5 + _HALF_LOG_2PI)  # the same for every sample
        loss = policy_loss + vf_coef * value_loss - ent_coef * entropy

        # Backward.
        grad_log_prob = torch.where(unclipped <= clipped, advantages, 0.0).mul_(ratio).mul_(-1.0 / batch)
        grad_value = value_error.mul(2.0 * vf_coef / batch)
        grad_mean = (z * inv_std).mul_(grad_log_prob.unsqueeze(1))
        torch.mv(z_squared.T, grad_log_prob, out=self._grad(log_std)).sub_(grad_log_prob.sum() + ent_coef)
        torch.mm(grad_mean.T, latent[0], out=self._grad(action_net.weight))
        torch.sum(grad_mean, 0, out=self._grad(action_net.bias))
        torch.mv(latent[1].T, grad_value, out=self._grad(value_net.weight)[0])
        torch.sum(grad_value, 0, keepdim=True, out=self._grad(value_net.bias))
        grad_latent = torch.empty_like(latent)
        torch.mm(grad_mean, action_net.weight, out=grad_latent[0])
        torch.outer(grad_value, value_net.weight[0], out=grad_latent[1])
        grad_out = grad_latent
        for index in range(len(linears) - 1, -1, -1):
            layer = linears[index]
            grad_pre = torch.ops.aten.tanh_backward(grad_out, hidden[index + 1])  # grad * (1 - h^2)
            torch.bmm(hidden[index].transpose(1, 2), grad_pre, out=self._grad(layer.weight))
            torch.sum(grad_pre, 1, keepdim=True, out=self._grad(layer.bias))
            if index:
                grad_out = torch.bmm(grad_pre, layer.weight.transpose(1, 2))

        return loss, minibatch_metrics(loss, policy_loss, value_loss, entropy, log_ratio, ratio, clip)

    @torch.no_grad()
    def clip_grad_norm_(self, max_norm: float) -> torch.Tensor:
        """``torch.nn.utils.clip_grad_norm_`` on the gradient: the global L2 norm (returned) and,
        above ``max_norm``, the same scaling ``max_norm / (norm + 1e-6)``."""
        norm = torch.linalg.vector_norm(self.flat)
        self.flat.mul_((max_norm / (norm + 1e-6)).clamp_(max=1.0))
        return norm
