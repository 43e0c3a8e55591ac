"""The SPR training step with its gradient written by hand: the REED hook's fast path on
state observations.

At the paper's walker settings (SGD, batch 12) an SPR step is mostly per-operation cost, not
arithmetic: autograd records ~70 nodes for :func:`reedrl.reed.spr.spr_forward` and the loss,
replays them one by one with a temporary for each, and the optimiser then reads every
gradient back. This step computes the same loss and gradient with about 60 kernels and no
graph. With plain SGD (no momentum, no weight decay: the walker and cheetah rows of Table 5)
each layer's update is applied in place by the weight-gradient product itself
(``W.baddbmm_(x^T, g, alpha=-lr)``), so no gradient is ever stored; with any other optimiser
(Adam) the gradients are written into one flat buffer that every ``.grad`` views, and the
optimiser steps on them as on autograd's. ``spr_forward`` + the loss + ``backward`` stays the
reference: ``tests/reed/test_spr_grad.py`` holds the two equal up to float rounding, and
``REEDConfig.gradient = "autograd"`` (or anything this module does not cover: frames, the image
heads, the image-augmentation task, sharded trunks) uses it.

The derivation, for member e (every member is independent; the loss sums their means):

- forward: ``z_s = f(s W_s + b_s)``, ``z_a = f(a W_a + b_a)``, ``h_0 = [z_s, z_a]``,
  ``h_l = f(h_{l-1} W_l + b_l)``, ``pred = h_pre(h_pro(g_d(h_L)))`` (all linear), and the
  target ``y = h_pro(f(s' W_s + b_s))`` without gradient, f the LeakyReLU;
- contrastive (NT-Xent over the 2N unit vectors v of ``[pred, y]``, logits ``S = v v^T / tau``):
  ``dL/dS_jk = (P_jk - [k = partner(j)]) / 2N`` with P the softmax of row j over k != j, so
  ``dL/dv = (G + G^T) v / tau``; through the normalisation ``dL/dx = (dv - v (v.dv)) / |x|``;
- distillation (``L = -mean_i cos(pred_i, y_i)``): ``dL/dpred_i = -(u_y - cos u_pred) / (N |pred_i|)``
  with u the unit vectors;
- each linear layer: ``x^T g`` for the weight, the column sum for the bias, ``g W^T`` for the
  input (computed before the layer's own update); each LeakyReLU: ``g`` where the output is
  positive, ``slope * g`` elsewhere.

Rows whose norm is below the 1e-8 floor of ``F.normalize`` / ``cosine_similarity`` (never in
practice: they would need an exactly collapsed embedding) are where the two may differ.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn

from reedrl.nn import EnsembleLinear
from reedrl.reed.losses import _EPS, _EXP_FLOOR

if TYPE_CHECKING:
    from reedrl.reed.spr import SPRHeads
    from reedrl.rewards.saf import SAFRewardNetwork


def _single_linear(module: nn.Module) -> EnsembleLinear | None:
    """The layer of ``Sequential(EnsembleLinear, LeakyReLU)``, else None."""
    layers = list(module.children()) if isinstance(module, nn.Sequential) else []
    if len(layers) == 2 and isinstance(layers[0], EnsembleLinear) and isinstance(layers[1], nn.LeakyReLU):
        return layers[0]
    return None


def _trunk_layers(trunk: nn.Module) -> list[EnsembleLinear] | None:
    """The linear layers of ``Sequential((EnsembleLinear, LeakyReLU) x L)``, else None."""
    children = list(trunk.children()) if isinstance(trunk, nn.Sequential) else []
    if not children or len(children) % 2:
        return None
    linears = children[0::2]
    activations = children[1::2]
    if all(isinstance(m, EnsembleLinear) for m in linears) and all(isinstance(m, nn.LeakyReLU) for m in activations):
        return linears  # type: ignore[return-value]
    return None


def _is_plain_sgd(optimizer: torch.optim.Optimizer) -> bool:
    """torch SGD whose update is exactly ``p -= lr * grad`` (one group, no momentum, decay, ...)."""
    if type(optimizer) is not torch.optim.SGD or len(optimizer.param_groups) != 1:
        return False
    group = optimizer.param_groups[0]
    return (
        group.get("momentum", 0) == 0
        and group.get("weight_decay", 0) == 0
        and not group.get("maximize", False)
        and not group.get("nesterov", False)
    )


class AnalyticSPRStep:
    """One SPR step (forward, loss, gradient, optimiser step) of ``network`` + ``heads``.

    Build it with :meth:`create`, which returns None where the step is not covered (see the
    module doc). ``optimizer`` must train exactly the SPR parameters (the shared encoders and
    trunk, then the heads). :meth:`step` returns the batch's loss (detached), as the reference
    ``loss.backward(); optimizer.step()`` would have, and leaves the parameters as it would.
    """

    def __init__(
        self,
        network: SAFRewardNetwork,
        heads: SPRHeads,
        objective: str,
        temperature: float,
        optimizer: torch.optim.Optimizer,
        state_layer: EnsembleLinear,
        action_layer: EnsembleLinear,
        trunk: list[EnsembleLinear],
    ) -> None:
        self.objective, self.temperature, self.optimizer = objective, float(temperature), optimizer
        self.state_layer, self.action_layer, self.trunk = state_layer, action_layer, trunk
        self.slope = float(_leaky_slope(network))
        self.state_embed = network.state_embed_size
        self.num_members = network.num_members
        self.chain = [heads.next_state_predictor, heads.projector]  # g_d, h_pro, [h_pre]
        if heads.predictor is not None:
            self.chain.append(heads.predictor)
        self.projector = heads.projector
        self.layers = [state_layer, action_layer, *trunk, *self.chain]
        params = [p for group in optimizer.param_groups for p in group["params"]]
        mine = [p for layer in self.layers for p in (layer.weight, layer.bias)]
        if {id(p) for p in params} != {id(p) for p in mine} or len(params) != len(mine):
            raise ValueError("AnalyticSPRStep: the optimiser must train exactly the SPR parameters")
        self.in_place = _is_plain_sgd(optimizer)
        self.grads: dict[int, torch.Tensor] = {}
        if not self.in_place:
            first = mine[0]
            self.flat = torch.zeros(sum(p.numel() for p in mine), dtype=first.dtype, device=first.device)
            offset = 0
            for p in mine:
                self.grads[id(p)] = self.flat[offset : offset + p.numel()].view_as(p)
                offset += p.numel()
        self._ones: torch.Tensor | None = None

    @classmethod
    def create(
        cls,
        network: nn.Module,
        heads: nn.Module,
        objective: str,
        temperature: float,
        optimizer: torch.optim.Optimizer,
    ) -> AnalyticSPRStep | None:
        """The fast step for this network and these heads, or None where it does not apply:
        a state encoder other than the SAF MLP (frames), heads other than the linear
        :class:`~reedrl.reed.spr.SPRHeads`, or a LeakyReLU slope <= 0."""
        from reedrl.reed.spr import SPRHeads

        if not isinstance(heads, SPRHeads) or objective not in ("contrastive", "distillation"):
            return None
        state_layer = _single_linear(getattr(network, "state_encoder", nn.Identity()))
        action_layer = _single_linear(getattr(network, "action_encoder", nn.Identity()))
        trunk = _trunk_layers(getattr(network, "trunk", nn.Identity()))
        if state_layer is None or action_layer is None or trunk is None or not _leaky_slope(network) > 0:
            return None
        return cls(network, heads, objective, temperature, optimizer, state_layer, action_layer, trunk)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ the step
    @torch.no_grad()
    def step(self, obs: torch.Tensor, actions: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """Train on one batch: obs, next_obs ``(N, obs_dim)``, actions ``(N, act_dim)``
        (shown to every member); returns the loss, summed over members."""
        num, slope = self.num_members, self.slope
        s, a = obs.expand(num, -1, -1), actions.expand(num, -1, -1)
        z_s = _leaky_(torch.baddbmm(self.state_layer.bias, s, self.state_layer.weight), slope)
        z_a = _leaky_(torch.baddbmm(self.action_layer.bias, a, self.action_layer.weight), slope)
        hidden = [torch.cat([z_s, z_a], dim=-1)]
        for layer in self.trunk:
            hidden.append(_leaky_(torch.baddbmm(layer.bias, hidden[-1], layer.weight), slope))
        chain_inputs = [hidden[-1]]
        for layer in self.chain:
            chain_inputs.append(torch.baddbmm(layer.bias, chain_inputs[-1], layer.weight))
        pred = chain_inputs.pop()
        next_embed = _leaky_(torch.baddbmm(self.state_layer.bias, next_obs.expand(num, -1, -1), self.state_layer.weight), slope)
        target = torch.baddbmm(self.projector.bias, next_embed, self.projector.weight)

        if self.objective == "contrastive":
            loss, grad = contrastive_loss_and_grad(pred, target, self.temperature)
        else:
            loss, grad = distillation_loss_and_grad(pred, target)

        lr = float(self.optimizer.param_groups[0]["lr"]) if self.in_place else 0.0
        for layer, x in zip(reversed(self.chain), reversed(chain_inputs), strict=True):
            grad = self._backward_linear(layer, x, grad, lr)
        for i in range(len(self.trunk) - 1, -1, -1):
            grad = _leaky_backward(grad, hidden[i + 1], slope)
            grad = self._backward_linear(self.trunk[i], hidden[i], grad, lr)
        grad_s = _leaky_backward(grad[..., : self.state_embed], z_s, slope)
        grad_a = _leaky_backward(grad[..., self.state_embed :], z_a, slope)
        self._backward_linear(self.state_layer, s, grad_s, lr, input_grad=False)
        self._backward_linear(self.action_layer, a, grad_a, lr, input_grad=False)
        if not self.in_place:
            for layer in self.layers:
                for p in (layer.weight, layer.bias):
                    p.grad = self.grads[id(p)]  # re-attached: another optimiser may have set it to None
            self.optimizer.step()
        return loss

    def _backward_linear(
        self, layer: EnsembleLinear, x: torch.Tensor, grad: torch.Tensor, lr: float, input_grad: bool = True
    ) -> torch.Tensor | None:
        """Gradient of ``baddbmm(b, x, W)``'s input (from the weight before its update); the
        layer's own gradient applied in place (plain SGD) or written to its ``.grad`` view."""
        grad_x = torch.bmm(grad, layer.weight.transpose(1, 2)) if input_grad else None
        ones = self._ones_row(grad)
        if self.in_place:
            layer.weight.baddbmm_(x.transpose(1, 2), grad, alpha=-lr)
            layer.bias.baddbmm_(ones, grad, alpha=-lr)
        else:
            torch.bmm(x.transpose(1, 2), grad, out=self.grads[id(layer.weight)])
            torch.bmm(ones, grad, out=self.grads[id(layer.bias)])
        return grad_x

    def _ones_row(self, like: torch.Tensor) -> torch.Tensor:
        """``(E, 1, N)`` ones: the bias gradient as a product (one kernel, as the update)."""
        rows = like.shape[1]
        if self._ones is None or self._ones.shape[2] != rows or self._ones.dtype != like.dtype:
            self._ones = torch.ones(self.num_members, 1, rows, dtype=like.dtype, device=like.device)
        return self._ones


def _leaky_slope(network: nn.Module) -> float:
    for module in network.modules():
        if isinstance(module, nn.LeakyReLU):
            return float(module.negative_slope)
    return 0.0


def _leaky_(x: torch.Tensor, slope: float) -> torch.Tensor:
    return torch.nn.functional.leaky_relu_(x, slope)


def _leaky_backward(grad: torch.Tensor, output: torch.Tensor, slope: float) -> torch.Tensor:
    """LeakyReLU's input gradient from its output (slope > 0: the output's sign is the input's)."""
    return torch.ops.aten.leaky_relu_backward(grad, output, slope, True)


# ---------------------------------------------------------------------- losses with gradients
def contrastive_loss_and_grad(
    pred: torch.Tensor, target: torch.Tensor, temperature: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`reedrl.reed.losses.contrastive_loss` of ``(E, N, D)`` inputs and its gradient in
    ``pred`` (target detached), the same value and clamp (see the module doc)."""
    num, rows, _ = pred.shape
    x = torch.cat([pred, target], dim=1)
    norm = torch.linalg.vector_norm(x, dim=-1, keepdim=True).clamp_min_(_EPS)
    v = x / norm
    logits = torch.bmm(v, v.transpose(1, 2)).div_(temperature)  # (E, 2N, 2N)
    partner = torch.cat([torch.arange(rows, 2 * rows), torch.arange(rows)]).to(x.device)
    positive = logits.gather(-1, partner.view(1, -1, 1).expand(num, -1, 1)).squeeze(-1)  # s_{j, partner(j)}
    diagonal = torch.eye(2 * rows, dtype=torch.bool, device=x.device)
    logits.masked_fill_(diagonal, float("-inf"))
    row_max = logits.amax(dim=-1, keepdim=True)
    shifted = logits.sub_(row_max)  # logits now hold s - max (-inf on the diagonal)
    kept = shifted >= -_EXP_FLOOR  # the clamp's gradient mask (the diagonal is -inf: False)
    weights = shifted.clamp_min_(-_EXP_FLOOR).exp_().masked_fill_(diagonal, 0.0)
    total = weights.sum(dim=-1, keepdim=True)
    per_anchor = row_max.squeeze(-1) + total.squeeze(-1).log() - positive
    loss = per_anchor.mean(dim=-1).sum()
    # dL/ds_jk = (softmax_jk [not clamped] - [k = partner]) / 2N
    grad_logits = weights.div_(total).mul_(kept)
    grad_logits[:, torch.arange(2 * rows, device=x.device), partner] -= 1.0
    grad_logits.div_(2 * rows * temperature)
    grad_v = torch.bmm(grad_logits + grad_logits.transpose(1, 2), v)
    grad_pred = grad_v[:, :rows]
    v_pred = v[:, :rows]
    grad_pred = (grad_pred - v_pred * (v_pred * grad_pred).sum(dim=-1, keepdim=True)) / norm[:, :rows]
    return loss, grad_pred


def distillation_loss_and_grad(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`reedrl.reed.losses.distillation_loss` of ``(E, N, D)`` inputs and its gradient in
    ``pred`` (target detached)."""
    rows = pred.shape[1]
    pred_norm = torch.linalg.vector_norm(pred, dim=-1, keepdim=True).clamp_min_(_EPS)
    target_norm = torch.linalg.vector_norm(target, dim=-1, keepdim=True).clamp_min_(_EPS)
    unit_pred, unit_target = pred / pred_norm, target / target_norm
    cosine = (unit_pred * unit_target).sum(dim=-1, keepdim=True)  # (E, N, 1)
    loss = -cosine.mean(dim=1).sum()
    grad_pred = (unit_target - cosine * unit_pred).div_(pred_norm).mul_(-1.0 / rows)
    return loss, grad_pred


__all__ = ["AnalyticSPRStep", "contrastive_loss_and_grad", "distillation_loss_and_grad"]
