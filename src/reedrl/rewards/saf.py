"""REED's state-action fusion (SAF) reward network, E members batched as one module.

Paper Sec. 4.1 ("State-Action Fusion Reward Network") and appendix listing
``build_saf_network`` / ``saf_forward``; SPEC.md "Reward model" and "REED":

    z_s  = LeakyReLU(Linear(obs, state_embed))            f_s, the state encoder
    z_a  = LeakyReLU(Linear(act, action_embed))           f_a, the action encoder
    z_sa = L x (Linear(hidden), LeakyReLU)(concat(z_s, z_a))   f_sa, the trunk
    r    = tanh(Linear(hidden, 1)(z_sa))                  the reward head

The SPR task (:mod:`reedrl.reed.spr`) trains f_s, f_a and f_sa through
:meth:`SAFRewardNetwork.state_action` and :meth:`SAFRewardNetwork.encode_state`; those modules
are the same objects the reward head reads, so nothing is copied between the two tasks.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator

import torch
from torch import nn

from reedrl.nn import EnsembleLinear
from reedrl.rewards.config import RewardModelConfig
from reedrl.rewards.layers import reset_ensemble_linear_, row_shards, sharded_forward


class SAFRewardNetwork(nn.Module):
    """E SAF reward members: ``forward(obs (E, N, obs_dim), actions (E, N, act_dim)) -> (E, N)``.

    ``state_encoder`` is its own submodule (``(E, N, obs_dim) -> (E, N, state_embed)``) so an
    image encoder (the listing's conv stack) can replace it without touching the rest.
    Sizes come from ``config``: ``state_embed_size``, ``action_embed_size``, ``hidden_units``,
    ``hidden_layers``, ``negative_slope`` (paper architecture table, SAF Reward column).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: RewardModelConfig,
        state_encoder: nn.Module | None = None,
    ) -> None:
        """``state_encoder``: a replacement f_s mapping ``(E, N, *obs_shape)`` to
        ``(E, N, state_embed_size)`` with a ``reset_parameters(generator)`` method (e.g.
        ``reedrl.nn.conv.EnsembleConvEncoder`` for images); ``None`` builds the state MLP."""
        super().__init__()
        num = config.ensemble_size
        self.num_members = num
        self.hidden_units = config.hidden_units
        self.state_embed_size = config.state_embed_size
        self.action_embed_size = config.action_embed_size
        # In place is safe: each activation overwrites a fresh baddbmm output that backward
        # does not need (LeakyReLU's gradient is recoverable from its output for slope > 0).
        inplace = config.negative_slope > 0
        activation = functools.partial(nn.LeakyReLU, config.negative_slope, inplace=inplace)
        if state_encoder is None:
            state_encoder = nn.Sequential(
                EnsembleLinear(num, obs_dim, config.state_embed_size), activation()
            )
        self.state_encoder: nn.Module = state_encoder
        self.action_encoder: nn.Module = nn.Sequential(
            EnsembleLinear(num, act_dim, config.action_embed_size), activation()
        )
        layers: list[nn.Module] = []
        width = config.state_embed_size + config.action_embed_size
        for _ in range(config.hidden_layers):
            layers += [EnsembleLinear(num, width, config.hidden_units), activation()]
            width = config.hidden_units
        self.trunk = nn.Sequential(*layers)
        self.head = EnsembleLinear(num, config.hidden_units, 1)

    # ------------------------------------------------------------------ encoders
    def encode_state(self, obs: torch.Tensor) -> torch.Tensor:
        """z_s = f_s(s): obs ``(E, N, obs_dim)`` (or ``(E, N, *obs_shape)``) -> ``(E, N, state_embed)``."""
        return self.state_encoder(obs)

    def encode_action(self, actions: torch.Tensor) -> torch.Tensor:
        """z_a = f_a(a): actions ``(E, N, act_dim)`` -> ``(E, N, action_embed)``."""
        return self.action_encoder(actions)

    def state_action(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """z_sa = f_sa(concat(z_s, z_a)): ``(E, N, obs_dim)``, ``(E, N, act_dim)`` -> ``(E, N, hidden)``.

        obs may be anything the state encoder maps to ``(E, N, state_embed)``: with the conv
        encoder, frames ``(E, N, C, H, W)`` or ``(N, C, H, W)`` shared by all members."""
        state = self.encode_state(obs)
        assert state.dim() == 3 and state.shape[0] == self.num_members, (tuple(obs.shape), tuple(state.shape))
        assert actions.dim() == 3 and actions.shape[:2] == state.shape[:2], (
            tuple(obs.shape),
            tuple(actions.shape),
        )
        fused = torch.cat([state, self.encode_action(actions)], dim=-1)
        # The trunk holds nearly all the FLOPs (hidden x hidden layers): split it over the CPU
        # threads like the base network does (see ``row_shards``).
        shards = row_shards(self.num_members, fused.shape[1], fused.device)
        return sharded_forward(self.trunk, fused, shards)

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Rewards ``(E, N)`` in (-1, 1): tanh(head(z_sa)) (listing ``saf_forward``, tanh final)."""
        return torch.tanh(self.head(self.state_action(obs, actions))).squeeze(-1)

    # ------------------------------------------------------------------ parameters
    def shared_parameters(self) -> Iterator[nn.Parameter]:
        """psi_s, psi_a, psi_sa: the parameters SPR shares with the reward (paper Sec. 4.1)."""
        for module in (self.state_encoder, self.action_encoder, self.trunk):
            yield from module.parameters()

    def head_parameters(self) -> Iterator[nn.Parameter]:
        """The reward head's parameters (trained by preferences only)."""
        yield from self.head.parameters()

    def reset_parameters(self, generator: torch.Generator) -> None:
        """Draw every parameter from ``generator`` (nn.Linear's default distribution).

        A replacement state encoder draws its own (its ``reset_parameters(generator)``); any
        other layer type fails loudly rather than keeping an unseeded initialisation.
        """
        custom = hasattr(self.state_encoder, "reset_parameters")  # nn.Sequential has none
        if custom:
            self.state_encoder.reset_parameters(generator)
        inside_custom = {id(m) for m in self.state_encoder.modules()} if custom else set()
        for module in self.modules():
            if id(module) in inside_custom:
                continue
            if isinstance(module, EnsembleLinear):
                reset_ensemble_linear_(module, generator)
            elif isinstance(module, (nn.Linear, nn.Conv2d, nn.BatchNorm1d, nn.LayerNorm)):
                raise NotImplementedError(
                    f"SAFRewardNetwork.reset_parameters: no seeded init for {type(module).__name__}"
                )
