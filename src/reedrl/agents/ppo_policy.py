"""PPO's Gaussian actor-critic: the reference network with separate trunks and the stacked one
the agent runs (both trunks in one batched matmul per layer), with their log-density, entropy
and seeded initialisation.

A module of its own, below the agent (:mod:`reedrl.agents.ppo`) and its hand-written gradient
(:mod:`reedrl.agents.ppo_grad`), which both read the network.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from reedrl.nn.ensemble import EnsembleLinear

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
# SB3 ``StateDependentNoiseDistribution.epsilon``: keeps the gSDE std above zero when every
# latent feature is zero (the variance is a sum of squared features).
_SDE_EPSILON = 1e-6
# Orthogonal-init gains of SB3 ``ActorCriticPolicy`` (ortho_init=True), which B-Pref keeps:
# openai/baselines' sqrt(2) for the hidden layers, a near-zero policy head so the initial mean
# action is ~0, gain 1 for the value head.
HIDDEN_GAIN = math.sqrt(2.0)
POLICY_HEAD_GAIN = 0.01
VALUE_HEAD_GAIN = 1.0


def _tanh_mlp(in_features: int, hidden_units: int, hidden_layers: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = in_features
    for _ in range(hidden_layers):
        layers += [nn.Linear(width, hidden_units), nn.Tanh()]
        width = hidden_units
    return nn.Sequential(*layers)


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """``sum_i log N(x_i; mean_i, std_i)`` over the last dim: ``(B, A)`` -> ``(B,)``."""
    return (-0.5 * ((x - mean) / std).square() - std.log() - _HALF_LOG_2PI).sum(-1)


def gaussian_entropy(std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian, summed over the last dim: ``(B, A)`` -> ``(B,)``."""
    return (0.5 + _HALF_LOG_2PI + std.log()).sum(-1)


def policy_std(mean: torch.Tensor, latent: torch.Tensor, log_std: torch.Tensor, use_sde: bool) -> torch.Tensor:
    """The policy's std ``(B, act_dim)``: ``exp(log_std)`` broadcast, or with gSDE
    ``sqrt(z^2 @ exp(log_std)^2 + 1e-6)`` on the detached last hidden layer ``z``."""
    if use_sde:
        return torch.sqrt(latent.detach().square() @ log_std.exp().square() + _SDE_EPSILON)
    return log_std.exp().expand_as(mean)


class GaussianActorCritic(nn.Module):
    """Separate policy and value MLPs (``hidden_layers`` x (Linear, tanh)) on the observation.

    Policy: unbounded Gaussian ``N(mean(s), std(s))`` over raw actions (the agent clips them
    for the env; log-probs are of the raw sample, as SB3). ``std`` is ``exp(log_std)`` with a
    state-independent ``log_std`` ``(act_dim,)``, or with ``use_sde`` (gSDE, full_std) the
    state-dependent ``sqrt(z^2 @ exp(log_std)^2 + 1e-6)``, ``log_std`` ``(hidden_units,
    act_dim)``, ``z`` the policy's last hidden layer, detached (SB3 ``learn_features=False``):
    the marginal law of ``mean + z @ W`` with ``W_jk ~ N(0, exp(log_std_jk))``.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_units: int, hidden_layers: int, use_sde: bool) -> None:
        super().__init__()
        self.use_sde = use_sde
        self.policy_trunk = _tanh_mlp(obs_dim, hidden_units, hidden_layers)
        self.action_net = nn.Linear(hidden_units, act_dim)
        self.value_trunk = _tanh_mlp(obs_dim, hidden_units, hidden_layers)
        self.value_net = nn.Linear(hidden_units, 1)
        self.log_std = nn.Parameter(torch.empty((hidden_units, act_dim) if use_sde else (act_dim,)))

    def reset_parameters(self, generator: torch.Generator, log_std_init: float) -> None:
        """Orthogonal weights (gains ``HIDDEN_GAIN``, ``POLICY_HEAD_GAIN``, ``VALUE_HEAD_GAIN``),
        zero biases, ``log_std = log_std_init`` (SB3 ``ActorCriticPolicy._build``)."""
        groups = ((self.policy_trunk, HIDDEN_GAIN), (self.value_trunk, HIDDEN_GAIN),
                  (self.action_net, POLICY_HEAD_GAIN), (self.value_net, VALUE_HEAD_GAIN))
        for module, gain in groups:
            _orthogonal_(module, gain, generator)
        with torch.no_grad():
            self.log_std.fill_(log_std_init)

    def distribution(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """obs ``(B, obs_dim)`` -> (mean, std, latent): ``(B, act_dim)`` twice and the policy's
        last hidden layer ``(B, hidden_units)`` (the gSDE features)."""
        latent = self.policy_trunk(obs)
        mean = self.action_net(latent)
        return mean, policy_std(mean, latent, self.log_std, self.use_sde), latent

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """obs ``(B, obs_dim)`` -> V(s) ``(B,)``."""
        return self.value_net(self.value_trunk(obs)).squeeze(-1)

    def evaluate(self, obs: torch.Tensor, raw_actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(obs ``(B, obs_dim)``, raw actions ``(B, act_dim)``) -> (log_prob, entropy, value),
        each ``(B,)`` (SB3 ``evaluate_actions``)."""
        mean, std, _ = self.distribution(obs)
        return gaussian_log_prob(raw_actions, mean, std), gaussian_entropy(std), self.value(obs)


class StackedGaussianActorCritic(nn.Module):
    """:class:`GaussianActorCritic` with its policy and value trunks stacked: member 0 of each
    :class:`~reedrl.nn.ensemble.EnsembleLinear` is the policy's layer, member 1 the value's, so
    both trunks take one batched matmul (``baddbmm``) and one tanh per hidden layer instead of
    two of each, and half as many backward nodes. That is the agent's fast path: a PPO
    minibatch at the paper's sizes (3 x 256, batch 128) is dominated by per-operation overhead,
    not by the matmuls. The same functions as the reference, from the same generator draws
    (``reset_parameters``), in the same parameter order; ``tests/agents/test_ppo.py`` holds the
    two equal (:func:`stacked_state_from_reference` converts a reference state dict).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_units: int, hidden_layers: int, use_sde: bool) -> None:
        super().__init__()
        self.use_sde = use_sde
        layers: list[nn.Module] = []
        width = obs_dim
        for _ in range(hidden_layers):
            layers += [EnsembleLinear(2, width, hidden_units), nn.Tanh()]
            width = hidden_units
        self.trunks = nn.Sequential(*layers)
        self.action_net = nn.Linear(hidden_units, act_dim)
        self.value_net = nn.Linear(hidden_units, 1)
        self.log_std = nn.Parameter(torch.empty((hidden_units, act_dim) if use_sde else (act_dim,)))

    def _linears(self) -> list[EnsembleLinear]:
        return [layer for layer in self.trunks if isinstance(layer, EnsembleLinear)]

    def reset_parameters(self, generator: torch.Generator, log_std_init: float) -> None:
        """As :meth:`GaussianActorCritic.reset_parameters`, draw for draw: the policy trunk's
        layers, the value trunk's, then the two heads."""
        with torch.no_grad():
            for member in (0, 1):
                for layer in self._linears():
                    weight = torch.empty(layer.out_features, layer.in_features, device=layer.weight.device)
                    nn.init.orthogonal_(weight, gain=HIDDEN_GAIN, generator=generator)
                    layer.weight[member].copy_(weight.T)  # EnsembleLinear keeps (in, out)
                    layer.bias[member].zero_()
            _orthogonal_(self.action_net, POLICY_HEAD_GAIN, generator)
            _orthogonal_(self.value_net, VALUE_HEAD_GAIN, generator)
            self.log_std.fill_(log_std_init)

    def reset_value_head(self, generator: torch.Generator) -> None:
        """Re-draw the final value Linear only, as :meth:`reset_parameters` draws it (orthogonal,
        gain ``VALUE_HEAD_GAIN``, bias 0), in place (B-Pref ``policy.reset_value()``)."""
        _orthogonal_(self.value_net, VALUE_HEAD_GAIN, generator)

    def heads(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """obs ``(B, obs_dim)`` -> (mean, std, latent, value): both trunks in one pass."""
        latents = self.trunks(obs.unsqueeze(0).expand(2, -1, -1))  # (2, B, hidden)
        latent = latents[0]
        mean = self.action_net(latent)
        std = policy_std(mean, latent, self.log_std, self.use_sde)
        return mean, std, latent, self.value_net(latents[1]).squeeze(-1)

    def distribution(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mean, std, latent, _ = self.heads(obs)
        return mean, std, latent

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """obs ``(B, obs_dim)`` -> V(s) ``(B,)``: the value member only."""
        x = obs
        for layer in self._linears():
            x = torch.addmm(layer.bias[1], x, layer.weight[1]).tanh()
        return self.value_net(x).squeeze(-1)

    def evaluate(self, obs: torch.Tensor, raw_actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mean, std, _, value = self.heads(obs)
        return gaussian_log_prob(raw_actions, mean, std), gaussian_entropy(std), value


def stacked_state_from_reference(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A :class:`GaussianActorCritic` state dict as :class:`StackedGaussianActorCritic`'s (for
    checkpoints written before the trunks were stacked, and for the equality tests)."""
    out = {key: value for key, value in state.items() if not key.startswith(("policy_trunk.", "value_trunk."))}
    layers = sorted({int(key.split(".")[1]) for key in state if key.startswith("policy_trunk.")})
    for index in layers:
        out[f"trunks.{index}.weight"] = torch.stack(
            [state[f"policy_trunk.{index}.weight"].T, state[f"value_trunk.{index}.weight"].T])
        out[f"trunks.{index}.bias"] = torch.stack(
            [state[f"policy_trunk.{index}.bias"], state[f"value_trunk.{index}.bias"]]).unsqueeze(1)
    return out


def _orthogonal_(module: nn.Module, gain: float, generator: torch.Generator) -> None:
    with torch.no_grad():
        for layer in module.modules():
            if isinstance(layer, nn.Linear):
                nn.init.orthogonal_(layer.weight, gain=gain, generator=generator)
                layer.bias.zero_()
