"""The SPR heads theta and the SPR forward pass (paper Sec. 4.1, listings
``build_spr_network`` / ``spr_forward``), for state observations, batched over members.

One SPR network per reward member (SPEC.md "REED"): member e's heads read member e's
state-action embedding z_sa from the shared :class:`~reedrl.rewards.saf.SAFRewardNetwork`.

    y_hat = h_pre(h_pro(g_d(z_sa(s_t, a_t))))     (h_pre only with the prediction head)
    y     = sg(h_pro(f_s(s_{t+1})))               same online f_s and h_pro, no EMA target
"""

from __future__ import annotations

import torch
from torch import nn

from reedrl.errors import ConfigError
from reedrl.nn import EnsembleLinear
from reedrl.rewards.ensemble import reset_ensemble_linear_
from reedrl.rewards.saf import SAFRewardNetwork


class SPRHeads(nn.Module):
    """theta = (g_d, h_pro, h_pre) for E members, all linear for state observations.

    Args:
        num_members: E, the reward ensemble size.
        hidden_units: width of z_sa (the SAF trunk's ``hidden_units``).
        state_embed_size: width of z_s (the SAF ``state_embed_size``).
        comparison_units: width of the compared projections y, y_hat. Paper architecture
            table, SPR Net "Comparison units": 5 walker, 4 cheetah, 10 quadruped,
            5 MetaWorld (state observations); 128 for image observations.
        prediction_head: build h_pre. Distillation REED uses it, contrastive REED does not
            (listing ``with_consistency_prediction_head``).
        generator: every parameter is drawn from it (nn.Linear's default distribution); the
            heads live on its device (move them with ``.to``).

    The image variants of h_pro/h_pre (BatchNorm/MLP/LayerNorm stacks) are
    :class:`ImageSPRHeads`.
    """

    def __init__(
        self,
        num_members: int,
        hidden_units: int,
        state_embed_size: int,
        comparison_units: int,
        prediction_head: bool,
        generator: torch.Generator,
    ) -> None:
        super().__init__()
        if not isinstance(generator, torch.Generator):
            raise TypeError(f"SPRHeads needs an explicit torch.Generator, got {type(generator).__name__}")
        for name, value in (
            ("reward.ensemble_size", num_members),
            ("reward.hidden_units", hidden_units),
            ("reward.state_embed_size", state_embed_size),
            ("reed.comparison_units", comparison_units),
        ):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name}: must be a positive integer, got {value!r}")
        self.num_members = num_members
        # Built on the meta device so EnsembleLinear's own init reads no global RNG.
        with torch.device("meta"):
            # g_d: one linear layer, so the dynamics knowledge has to live in z_sa (Sec. 4.1).
            self.next_state_predictor = EnsembleLinear(num_members, hidden_units, state_embed_size)
            self.projector = EnsembleLinear(num_members, state_embed_size, comparison_units)
            self.predictor: EnsembleLinear | None = (
                EnsembleLinear(num_members, comparison_units, comparison_units)
                if prediction_head
                else None
            )
        self.to_empty(device=generator.device)
        self.reset_parameters(generator)

    def reset_parameters(self, generator: torch.Generator) -> None:
        for module in (self.next_state_predictor, self.projector, self.predictor):
            if module is not None:
                reset_ensemble_linear_(module, generator)

    def predict(self, state_action: torch.Tensor) -> torch.Tensor:
        """y_hat: z_sa ``(E, N, hidden)`` -> ``(E, N, comparison_units)``."""
        pred = self.projector(self.next_state_predictor(state_action))
        if self.predictor is not None:
            pred = self.predictor(pred)
        return pred

    def project(self, state_embed: torch.Tensor) -> torch.Tensor:
        """h_pro: z_s ``(E, N, state_embed)`` -> ``(E, N, comparison_units)``."""
        return self.projector(state_embed)


class MemberBatchNorm(nn.Module):
    """BatchNorm1d over the batch for each member and feature: ``(E, N, D) -> (E, N, D)``.

    One ``BatchNorm1d(E * D)`` on ``(N, E * D)``: the same statistics as E separate layers."""

    def __init__(self, num_members: int, features: int) -> None:
        super().__init__()
        self.num_members, self.features = num_members, features
        self.norm = nn.BatchNorm1d(num_members * features)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        num, rows, features = x.shape
        flat = x.transpose(0, 1).reshape(rows, num * features)
        return self.norm(flat).reshape(rows, num, features).transpose(0, 1)


class MemberLayerNorm(nn.Module):
    """LayerNorm over the features with a per-member affine: ``(E, N, D) -> (E, N, D)``."""

    def __init__(self, num_members: int, features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_members, 1, features))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.layer_norm(x, x.shape[-1:]) * self.weight + self.bias


class ImageSPRHeads(nn.Module):
    """theta for image observations, per the listing's ``image_observations`` branch:

    - g_d: Linear(hidden, state_embed) (as for states);
    - h_pro: BatchNorm1d(state_embed), ReLU, Linear(state_embed, comparison_hidden), ReLU,
      Linear(comparison_hidden, comparison_units), LayerNorm(comparison_units);
    - h_pre (distillation only): ReLU, Linear(comparison_units, comparison_hidden), ReLU,
      Linear(comparison_hidden, comparison_units), LayerNorm(comparison_units).

    ``comparison_units`` is 128 for images (paper Table 6). The listing's
    ``consistency_comparison_hidden_size`` has no value in the paper: the default 256 (the
    trunk width) is our assumption. Same ``predict``/``project`` interface as :class:`SPRHeads`.
    """

    def __init__(
        self,
        num_members: int,
        hidden_units: int,
        state_embed_size: int,
        prediction_head: bool,
        generator: torch.Generator,
        comparison_units: int = 128,
        comparison_hidden: int = 256,
    ) -> None:
        super().__init__()
        if not isinstance(generator, torch.Generator):
            raise TypeError(f"ImageSPRHeads needs an explicit torch.Generator, got {type(generator).__name__}")
        self.num_members = num_members
        with torch.device("meta"):
            self.next_state_predictor = EnsembleLinear(num_members, hidden_units, state_embed_size)
            self.projector = nn.Sequential(
                MemberBatchNorm(num_members, state_embed_size),
                nn.ReLU(),
                EnsembleLinear(num_members, state_embed_size, comparison_hidden),
                nn.ReLU(),
                EnsembleLinear(num_members, comparison_hidden, comparison_units),
                MemberLayerNorm(num_members, comparison_units),
            )
            self.predictor: nn.Module | None = (
                nn.Sequential(
                    nn.ReLU(),
                    EnsembleLinear(num_members, comparison_units, comparison_hidden),
                    nn.ReLU(),
                    EnsembleLinear(num_members, comparison_hidden, comparison_units),
                    MemberLayerNorm(num_members, comparison_units),
                )
                if prediction_head
                else None
            )
        self.to_empty(device=generator.device)
        self.reset_parameters(generator)

    def reset_parameters(self, generator: torch.Generator) -> None:
        for module in self.modules():
            if isinstance(module, EnsembleLinear):
                reset_ensemble_linear_(module, generator)
            elif isinstance(module, MemberLayerNorm):
                nn.init.ones_(module.weight)
                nn.init.zeros_(module.bias)
            elif isinstance(module, MemberBatchNorm):
                module.norm.reset_parameters()
                module.norm.reset_running_stats()

    def predict(self, state_action: torch.Tensor) -> torch.Tensor:
        """y_hat: z_sa ``(E, N, hidden)`` -> ``(E, N, comparison_units)``."""
        pred = self.projector(self.next_state_predictor(state_action))
        return self.predictor(pred) if self.predictor is not None else pred

    def project(self, state_embed: torch.Tensor) -> torch.Tensor:
        """h_pro: z_s ``(E, N, state_embed)`` -> ``(E, N, comparison_units)``."""
        return self.projector(state_embed)


def spr_forward(
    network: SAFRewardNetwork,
    heads: SPRHeads | ImageSPRHeads,
    obs: torch.Tensor,
    actions: torch.Tensor,
    next_obs: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(pred, target), both ``(E, N, comparison_units)``, per the listing ``spr_forward``.

    obs ``(N, obs_dim)`` or ``(E, N, obs_dim)``, actions ``(N, act_dim)`` or ``(E, N, act_dim)``,
    next_obs like obs (for k-step REED: s_{t+k}). 2-D inputs are shown to every member.
    ``target`` is computed under ``no_grad`` with the online state encoder and projector.
    """
    num = network.num_members
    if heads.num_members != num:
        raise ConfigError(f"reed: SPR heads have {heads.num_members} members, the network {num}")
    obs, actions, next_obs = (_members(x, num, name) for x, name in (
        (obs, "obs"), (actions, "actions"), (next_obs, "next_obs")
    ))
    if not (obs.shape[1] == actions.shape[1] == next_obs.shape[1]):
        raise ConfigError(
            f"obs/actions/next_obs: batch sizes differ, {tuple(obs.shape)}, "
            f"{tuple(actions.shape)}, {tuple(next_obs.shape)}"
        )
    pred = heads.predict(network.state_action(obs, actions))
    # No gradient from the target branch into f_s or h_pro (the listing's torch.no_grad).
    with torch.no_grad():
        target = heads.project(network.encode_state(next_obs))
    return pred, target


def _members(x: torch.Tensor, num: int, name: str) -> torch.Tensor:
    if x.dim() == 2:
        return x.unsqueeze(0).expand(num, -1, -1)
    if x.dim() != 3 or x.shape[0] != num:
        raise ConfigError(f"{name}: expected (N, d) or ({num}, N, d), got {tuple(x.shape)}")
    return x
