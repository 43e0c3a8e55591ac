"""The SPR heads theta, the SPR forward pass (paper Sec. 4.1, listings ``build_spr_network``
/ ``spr_forward``) and the SPR task the REED schedule trains, for state and image
observations, batched over members.

One SPR network per reward member (SPEC.md "REED"): member e's heads read member e's
state-action embedding z_sa from the shared :class:`~reedrl.rewards.saf.SAFRewardNetwork`.

    y_hat = h_pre(h_pro(g_d(z_sa(s_t, a_t))))     (h_pre only with the prediction head)
    y     = sg(h_pro(f_s(s_{t+1})))               same online f_s and h_pro, no EMA target

With image observations s_t is the frame of step t (paper Sec. 5, App. "Train
Hyper-parameters"): f_s is the conv encoder and h_pro, h_pre the listing's
BatchNorm/MLP/LayerNorm stacks (:class:`ImageSPRHeads`).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from torch import nn

from reedrl.data.replay import ReplayBuffer
from reedrl.errors import ConfigError
from reedrl.nn import EnsembleLinear
from reedrl.reed.config import REEDConfig
from reedrl.reed.diagnostics import collapse_metrics
from reedrl.reed.sources import BatchSource, DeviceRows, GatheredRows
from reedrl.rewards.ensemble import RewardEnsemble, reset_ensemble_linear_
from reedrl.rewards.saf import SAFRewardNetwork

HOLDOUT_EVAL_LIMIT = 8192
"""Held-out transitions scored per update (at most; evenly spaced over the held-out set), state
observations, in training-size batches (the metric needs no more)."""
IMAGE_HOLDOUT_EVAL_LIMIT = 1024
"""Held-out transitions scored per update, frames (each costs a conv forward)."""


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
        require_torch_generator(generator, "SPRHeads")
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
        require_torch_generator(generator, "ImageSPRHeads")
        self.num_members = num_members
        with torch.device("meta"):
            self.next_state_predictor = EnsembleLinear(num_members, hidden_units, state_embed_size)
            self.projector, self.predictor = image_comparison_layers(
                num_members, state_embed_size, prediction_head, comparison_units, comparison_hidden
            )
        self.to_empty(device=generator.device)
        self.reset_parameters(generator)

    def reset_parameters(self, generator: torch.Generator) -> None:
        reset_image_heads_(self, generator)

    def predict(self, state_action: torch.Tensor) -> torch.Tensor:
        """y_hat: z_sa ``(E, N, hidden)`` -> ``(E, N, comparison_units)``."""
        pred = self.projector(self.next_state_predictor(state_action))
        return self.predictor(pred) if self.predictor is not None else pred

    def project(self, state_embed: torch.Tensor) -> torch.Tensor:
        """h_pro: z_s ``(E, N, state_embed)`` -> ``(E, N, comparison_units)``."""
        return self.projector(state_embed)


def image_projector(num_members: int, embed_size: int, hidden: int, units: int) -> nn.Sequential:
    """The listing's image h_pro (MOSAIC's projector): BatchNorm1d, ReLU, Linear, ReLU, Linear,
    LayerNorm, per member: ``(E, N, embed_size) -> (E, N, units)``. Uninitialised: see
    :func:`reset_image_heads_`."""
    return nn.Sequential(
        MemberBatchNorm(num_members, embed_size),
        nn.ReLU(),
        EnsembleLinear(num_members, embed_size, hidden),
        nn.ReLU(),
        EnsembleLinear(num_members, hidden, units),
        MemberLayerNorm(num_members, units),
    )


def image_predictor(num_members: int, units: int, hidden: int) -> nn.Sequential:
    """The listing's image h_pre: ReLU, Linear, ReLU, Linear, LayerNorm: ``(E, N, units) -> same``."""
    return nn.Sequential(
        nn.ReLU(),
        EnsembleLinear(num_members, units, hidden),
        nn.ReLU(),
        EnsembleLinear(num_members, hidden, units),
        MemberLayerNorm(num_members, units),
    )


def image_comparison_layers(
    num_members: int, state_embed_size: int, prediction_head: bool, comparison_units: int, comparison_hidden: int
) -> tuple[nn.Sequential, nn.Sequential | None]:
    """The image heads' h_pro and (with ``prediction_head``, for distillation) h_pre, uninitialised."""
    projector = image_projector(num_members, state_embed_size, comparison_hidden, comparison_units)
    predictor = image_predictor(num_members, comparison_units, comparison_hidden) if prediction_head else None
    return projector, predictor


def require_torch_generator(generator: object, owner: str) -> torch.Generator:
    """``generator`` if it is a ``torch.Generator`` (heads are initialised from it), else TypeError."""
    if not isinstance(generator, torch.Generator):
        raise TypeError(f"{owner} needs an explicit torch.Generator, got {type(generator).__name__}")
    return generator


def reset_image_heads_(heads: nn.Module, generator: torch.Generator) -> None:
    """Initialise every layer of ``heads`` in registration order: linear layers from
    ``generator`` (nn.Linear's law), norms to their identity affine and fresh statistics."""
    for module in heads.modules():
        if isinstance(module, EnsembleLinear):
            reset_ensemble_linear_(module, generator)
        elif isinstance(module, MemberLayerNorm):
            nn.init.ones_(module.weight)
            nn.init.zeros_(module.bias)
        elif isinstance(module, MemberBatchNorm):
            module.norm.reset_parameters()
            module.norm.reset_running_stats()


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
    With the conv state encoder obs and next_obs are frames ``(N, C, H, W)`` (shared, passed
    as they are: the encoder's first conv serves all members at once) or ``(E, N, C, H, W)``.
    ``target`` is computed under ``no_grad`` with the online state encoder and projector.
    """
    num = network.num_members
    if heads.num_members != num:
        raise ConfigError(f"reed: SPR heads have {heads.num_members} members, the network {num}")
    actions = _members(actions, num, "actions")
    if obs.dim() < 4:  # states; frames go to the conv encoder as given
        obs, next_obs = _members(obs, num, "obs"), _members(next_obs, num, "next_obs")
    if not (_rows(obs) == actions.shape[1] == _rows(next_obs)):
        raise ConfigError(
            f"obs/actions/next_obs: batch sizes differ, {tuple(obs.shape)}, "
            f"{tuple(actions.shape)}, {tuple(next_obs.shape)}"
        )
    pred = heads.predict(network.state_action(obs, actions))
    # No gradient from the target branch into f_s or h_pro (the listing's torch.no_grad).
    with torch.no_grad():
        target = heads.project(network.encode_state(next_obs))
    return pred, target


def _rows(x: torch.Tensor) -> int:
    """Batch size of states ``(E, N, d)`` or frames ``(N, C, H, W)`` / ``(E, N, C, H, W)``."""
    return int(x.shape[0] if x.dim() == 4 else x.shape[1])


def _members(x: torch.Tensor, num: int, name: str) -> torch.Tensor:
    if x.dim() == 2:
        return x.unsqueeze(0).expand(num, -1, -1)
    if x.dim() != 3 or x.shape[0] != num:
        raise ConfigError(f"{name}: expected (N, d) or ({num}, N, d), got {tuple(x.shape)}")
    return x


class SPRTask:
    """REED's task for the schedule in :mod:`reedrl.reed.task`: SPR on every buffered
    ``(s_t, a_t, s_{t+k})`` (paper Alg. 1), sharing f_s, f_a and f_sa with the reward members.

    State observations use :class:`SPRHeads` and :class:`DeviceRows`; a pixel reward model
    (``reward.obs=pixels``) uses :class:`ImageSPRHeads` on ``(frame_t, a_t, frame_{t+k})``
    gathered per batch from the buffer's frame store.
    """

    prefix = "reed"

    def __init__(
        self, config: REEDConfig, objective: str, reward_model: RewardEnsemble, generator: torch.Generator
    ) -> None:
        self.config, self.frames = config, reward_model.observes_frames
        distillation = objective == "distillation"
        if self.frames:
            self.heads: SPRHeads | ImageSPRHeads = ImageSPRHeads(
                reward_model.num_members,
                reward_model.config.hidden_units,
                reward_model.config.state_embed_size,
                prediction_head=distillation,
                generator=generator,
                comparison_units=config.comparison_units,
                comparison_hidden=config.comparison_hidden,
            ).to(reward_model.device)
        else:
            self.heads = SPRHeads(
                reward_model.num_members,
                reward_model.config.hidden_units,
                reward_model.config.state_embed_size,
                config.comparison_units,
                prediction_head=distillation,
                generator=generator,
            ).to(reward_model.device)
        self.generator: torch.Generator | None = None  # nothing random after construction
        self.holdout_limit = IMAGE_HOLDOUT_EVAL_LIMIT if self.frames else HOLDOUT_EVAL_LIMIT

    def shared_parameters(self, network: SAFRewardNetwork) -> Iterator[nn.Parameter]:
        """psi_s, psi_a, psi_sa: what SPR trains in the reward network (paper Sec. 4.1)."""
        yield from network.shared_parameters()

    def source(self, buffer: ReplayBuffer, device: torch.device) -> BatchSource:
        """Rows ``(obs or frame_t, a_t, next obs or frame_{t+k})`` of the buffer, at most
        ``config.max_transitions`` of the most recent."""
        index, target_index = buffer.future_pairs(self.config.k)
        if self.frames:
            frames = buffer.frames
            if frames is None:
                raise ConfigError("reward.obs=pixels: REED needs a replay buffer that stores frames")
            # The newest transition's next frame is rendered but not stored until the next add.
            known = frames.next_frame_known(target_index)
            index, target_index = index[known], target_index[known]
        limit = self.config.max_transitions
        if limit is not None and len(index) > limit:
            index, target_index = index[-limit:], target_index[-limit:]
        if not self.frames:
            return DeviceRows((buffer.obs[index], buffer.actions[index], buffer.next_obs[target_index]), index, device)
        store = buffer.frames
        assert store is not None

        def gather(rows: np.ndarray) -> tuple[np.ndarray, ...]:
            return (store.frames(index[rows]), buffer.actions[index[rows]], store.next_frames(target_index[rows]))

        return GatheredRows(gather, index, device)

    def forward(self, network: SAFRewardNetwork, batch: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        obs, actions, next_obs = batch
        return spr_forward(network, self.heads, obs, actions, next_obs)

    def diagnostics(self, network: SAFRewardNetwork, batch: tuple[torch.Tensor, ...]) -> dict[str, float]:
        obs, _, next_obs = batch
        return collapse_metrics(network, obs, next_obs)
