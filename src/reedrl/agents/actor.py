"""SAC's policy: a tanh-squashed diagonal Gaussian (pytorch_sac ``DiagGaussianActor``, as in B-Pref).

Sampling takes an explicit ``torch.Generator`` (``torch.distributions`` cannot), and the
log-density is written out so that one forward pass serves both the action and its log-prob.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from reedrl.nn import EnsembleLinear

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
_LOG_2 = math.log(2.0)


def mlp(in_features: int, out_features: int, hidden_units: int, hidden_layers: int) -> nn.Sequential:
    """``hidden_layers`` x (Linear ``hidden_units``, ReLU), then Linear ``out_features``
    (pytorch_sac ``utils.mlp``; ``hidden_layers=0`` is a single Linear). The ReLUs work in
    place: addmm's backward needs only its inputs and ReLU's only its output."""
    layers: list[nn.Module] = []
    width = in_features
    for _ in range(hidden_layers):
        layers += [nn.Linear(width, hidden_units), nn.ReLU(inplace=True)]
        width = hidden_units
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)


def orthogonal_init_(module: nn.Module, generator: torch.Generator) -> None:
    """Orthogonal weights and zero biases for every (Ensemble)Linear in ``module``.

    pytorch_sac / B-Pref ``utils.weight_init`` does this for actor and critic; each ensemble
    member gets its own orthogonal ``(in, out)`` matrix.
    """
    with torch.no_grad():
        for layer in module.modules():
            if isinstance(layer, nn.Linear):
                nn.init.orthogonal_(layer.weight, generator=generator)
                layer.bias.zero_()
            elif isinstance(layer, EnsembleLinear):
                for member_weight in layer.weight:
                    nn.init.orthogonal_(member_weight, generator=generator)
                layer.bias.zero_()


def squash_log_det(pre_tanh: torch.Tensor) -> torch.Tensor:
    """``log(1 - tanh(u)^2)`` elementwise, in the stable form ``2 (log 2 - u - softplus(-2u))``
    (pytorch_sac ``TanhTransform.log_abs_det_jacobian``)."""
    return 2.0 * (_LOG_2 - pre_tanh - F.softplus(-2.0 * pre_tanh))


class SquashedGaussianActor(nn.Module):
    """obs ``(B, obs_dim)`` -> action ``tanh(mean + std * eps)`` in ``(-1, 1)^act_dim``.

    The trunk outputs ``(mean, raw_log_std)``; ``log_std = min + (max - min) * (tanh(raw) + 1) / 2``
    keeps it inside ``[log_std_min, log_std_max]`` with a smooth gradient (pytorch_sac).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden_units: int,
        hidden_layers: int,
        log_std_min: float,
        log_std_max: float,
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.log_std_min, self.log_std_max = log_std_min, log_std_max
        self.trunk = mlp(obs_dim, 2 * act_dim, hidden_units, hidden_layers)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """obs ``(B, obs_dim)`` -> (mean, log_std), each ``(B, act_dim)`` (pre-tanh space)."""
        mean, raw_log_std = self.trunk(obs).chunk(2, dim=-1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(raw_log_std) + 1.0)
        return mean, log_std

    def sample(self, obs: torch.Tensor, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised sample: obs ``(B, obs_dim)`` -> (action ``(B, act_dim)``, log_prob ``(B, 1)``).

        ``log_prob = sum_i [log N(u_i; mean_i, std_i) - log(1 - tanh(u_i)^2)]`` with ``u = mean + std * eps``;
        ``(u - mean) / std`` is ``eps`` exactly, so the Gaussian term needs no division.
        """
        mean, log_std = self(obs)
        eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        pre_tanh = mean + log_std.exp() * eps
        log_prob = (-0.5 * eps.square() - log_std - _HALF_LOG_2PI - squash_log_det(pre_tanh)).sum(-1, keepdim=True)
        return torch.tanh(pre_tanh), log_prob

    def mode(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic action ``tanh(mean)``, ``(B, act_dim)`` (pytorch_sac ``dist.mean``)."""
        mean, _ = self(obs)
        return torch.tanh(mean)
