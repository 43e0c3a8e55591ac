"""The image-augmentation SSL ablation (paper App. "Image Aug. Task Details"): REED's schedule,
but the auxiliary task compares a frame with an augmented view of the same frame, so the
learned representation encodes no dynamics.

Per the paper's listings ``build_ssl_network`` / ``ssl_forward``, per reward member:

    y_hat = h_pre(h_pro(f_s(x)))          h_pre only for distillation (SimSiam)
    y     = sg(h_pro(f_s(aug(x))))        same online f_s and h_pro, no gradient

f_s is the SAF reward network's conv state encoder, the only module shared with the reward
("The state encoder is shared between the reward and the SSL Image Augmentation networks");
h_pro and h_pre are the listing's BatchNorm/MLP/LayerNorm stacks (MOSAIC's). ``aug`` is the
paper's weak (default: "Use Strong Augmentations False") or strong set
(:mod:`reedrl.reed.augment`). Losses: REED's distillation (-cos) or contrastive (NT-Xent).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from torch import nn

from reedrl.data.replay import ReplayBuffer
from reedrl.errors import ConfigError
from reedrl.reed.augment import STRONG_AUGMENT, WEAK_AUGMENT, augment
from reedrl.reed.config import REEDConfig
from reedrl.reed.diagnostics import EMBEDDING_STD_KEY, embedding_std
from reedrl.reed.sources import BatchSource, GatheredRows
from reedrl.reed.spr import image_comparison_layers, require_torch_generator, reset_image_heads_
from reedrl.rewards.ensemble import RewardEnsemble
from reedrl.rewards.saf import SAFRewardNetwork

HOLDOUT_EVAL_LIMIT = 1024
"""Held-out frames scored per update (each costs two conv forwards), in training-size batches."""


class ImageAugHeads(nn.Module):
    """h_pro (and for distillation h_pre) of the SSL network, E members batched.

    ``predict(z_s)``: ``(E, N, state_embed) -> (E, N, comparison_units)`` = h_pre(h_pro(z_s));
    ``project(z_s)``: h_pro(z_s). Paper architecture table: comparison units 128 (image);
    ``comparison_hidden`` is not given (256, ml-reed's default).
    """

    def __init__(
        self,
        num_members: int,
        state_embed_size: int,
        prediction_head: bool,
        generator: torch.Generator,
        comparison_units: int = 128,
        comparison_hidden: int = 256,
    ) -> None:
        super().__init__()
        require_torch_generator(generator, "ImageAugHeads")
        self.num_members = num_members
        with torch.device("meta"):
            self.projector, self.predictor = image_comparison_layers(
                num_members, state_embed_size, prediction_head, comparison_units, comparison_hidden
            )
        self.to_empty(device=generator.device)
        reset_image_heads_(self, generator)

    def predict(self, state_embed: torch.Tensor) -> torch.Tensor:
        pred = self.projector(state_embed)
        return self.predictor(pred) if self.predictor is not None else pred

    def project(self, state_embed: torch.Tensor) -> torch.Tensor:
        return self.projector(state_embed)


def image_aug_forward(
    network: SAFRewardNetwork, heads: ImageAugHeads, frames: torch.Tensor, augmented: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(pred, target), both ``(E, N, comparison_units)``, per the listing ``ssl_forward``.

    frames, augmented: ``(N, C, H, W)`` float in [0, 1] (or uint8), shown to every member;
    ``augmented[i]`` is a view of ``frames[i]``. The target branch runs under ``no_grad``.
    """
    if frames.shape != augmented.shape or frames.dim() != 4:
        raise ConfigError(
            f"frames/augmented: need equal (N, C, H, W) shapes, got {tuple(frames.shape)} and {tuple(augmented.shape)}"
        )
    pred = heads.predict(network.encode_state(frames))
    with torch.no_grad():
        target = heads.project(network.encode_state(augmented))
    return pred, target


class ImageAugTask:
    """The ablation's task for the schedule in :mod:`reedrl.reed.task`: every buffered frame,
    against its augmented view. Trains f_s and the heads only."""

    prefix = "image_aug"

    def __init__(
        self, config: REEDConfig, objective: str, reward_model: RewardEnsemble, generator: torch.Generator
    ) -> None:
        if not reward_model.observes_frames:
            raise ConfigError("the image-augmentation task needs reward.obs=pixels (it augments frames)")
        self.config = config
        self.augment_config = WEAK_AUGMENT if config.augmentation == "weak" else STRONG_AUGMENT
        self.heads = ImageAugHeads(
            reward_model.num_members,
            reward_model.config.state_embed_size,
            prediction_head=objective == "distillation",
            generator=generator,
            comparison_units=config.comparison_units,
            comparison_hidden=config.comparison_hidden,
        ).to(reward_model.device)
        # The augmentations' random stream; its state is checkpointed with the hook.
        self.generator: torch.Generator | None = generator
        self.holdout_limit = HOLDOUT_EVAL_LIMIT

    def shared_parameters(self, network: SAFRewardNetwork) -> Iterator[nn.Parameter]:
        """psi_s only: the ablation shares the state encoder, not f_a or f_sa (paper App.)."""
        yield from network.state_encoder.parameters()

    def source(self, buffer: ReplayBuffer, device: torch.device) -> BatchSource:
        """The frame of every stored transition, oldest first; at most ``max_transitions`` of
        the most recent."""
        store = buffer.frames
        if store is None:
            raise ConfigError("reward.obs=pixels: the image-augmentation task needs a buffer that stores frames")
        size = len(buffer)
        index = (buffer.total_added - size + np.arange(size)) % buffer.capacity
        limit = self.config.max_transitions
        if limit is not None and size > limit:
            index = index[-limit:]
        return GatheredRows(lambda rows: (store.frames(index[rows]),), index, device)

    def forward(self, network: SAFRewardNetwork, batch: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        assert self.generator is not None
        (frames,) = batch
        raw = frames.float() / 255.0 if frames.dtype == torch.uint8 else frames
        augmented = augment(raw, self.augment_config, self.generator)
        online = augment(raw, self.augment_config, self.generator) if self.config.augment_online else raw
        return image_aug_forward(network, self.heads, online, augmented)

    def diagnostics(self, network: SAFRewardNetwork, batch: tuple[torch.Tensor, ...]) -> dict[str, float]:
        """``image_aug/embedding_std``: the spread of f_s over the batch (~0: collapsed)."""
        with torch.no_grad():
            z = network.encode_state(batch[0])
        return {EMBEDDING_STD_KEY.replace("reed/", f"{self.prefix}/"): embedding_std(z)}
