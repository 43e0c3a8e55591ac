"""The REED schedule: train a self-supervised task on the replay buffer before reward updates.

Paper Alg. 1: every feedback session, before queries are selected, the SPR network (which
shares the state encoder, action encoder and state-action trunk with each reward member) is
trained on all buffered (s_t, a_t, s_{t+k}); the reward members then train on preferences
from those shared modules. The modules are shared objects, so nothing is copied.

The schedule is the same for every task (paper App. "Image Aug. Task Details": the ablation
"is the same as PEBBLE + REED ... except" for the task), so the task is a part of the hook,
chosen by name from :data:`TASKS`:

- ``spr``: REED's temporal-consistency task (:class:`reedrl.reed.spr.SPRTask`), on states or
  frames;
- ``image-aug``: the image-augmentation ablation (:class:`reedrl.reed.image_aug.ImageAugTask`).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Iterator
from typing import Protocol

import numpy as np
import torch
from torch import nn

from reedrl.algorithms.hooks import LoopHook, SessionContext
from reedrl.data.replay import ReplayBuffer
from reedrl.errors import lookup
from reedrl.nn import optim
from reedrl.reed.config import OBJECTIVES, REEDConfig
from reedrl.reed.image_aug import ImageAugTask
from reedrl.reed.losses import contrastive_loss, distillation_loss, top1_accuracy
from reedrl.reed.sources import BatchSource, held_out
from reedrl.reed.spr import HOLDOUT_EVAL_LIMIT, SPRTask
from reedrl.reed.spr_grad import AnalyticSPRStep
from reedrl.rewards import RewardEnsemble
from reedrl.rewards.ensemble import row_shards
from reedrl.rewards.saf import SAFRewardNetwork

__all__ = ["HOLDOUT_EVAL_LIMIT", "TASKS", "AuxiliaryTask", "REEDHook"]


class AuxiliaryTask(Protocol):
    """A self-supervised task on buffered data that shares modules with the reward network.

    Attributes: ``prefix`` (metric namespace, e.g. ``reed``), ``heads`` (its own trained
    modules), ``generator`` (a torch generator it draws from while training, checkpointed by
    the hook; None if it draws nothing) and ``holdout_limit`` (held-out rows scored per update,
    in batches of the training size).
    """

    prefix: str
    heads: nn.Module
    generator: torch.Generator | None
    holdout_limit: int

    def shared_parameters(self, network: SAFRewardNetwork) -> Iterator[nn.Parameter]:
        """The reward network's parameters this task trains."""

    def source(self, buffer: ReplayBuffer, device: torch.device) -> BatchSource:
        """This update's dataset: rows of the buffer."""

    def forward(self, network: SAFRewardNetwork, batch: tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, torch.Tensor]:
        """(pred, target) ``(E, N, D)`` of a batch; target without gradient."""

    def diagnostics(self, network: SAFRewardNetwork, batch: tuple[torch.Tensor, ...]) -> dict[str, float]:
        """Representation diagnostics on a held-out batch (no gradient)."""


TaskFactory = Callable[[REEDConfig, str, RewardEnsemble, torch.Generator], AuxiliaryTask]
TASKS: dict[str, TaskFactory] = {"spr": SPRTask, "image-aug": ImageAugTask}
"""Auxiliary tasks by name: ``factory(config, objective, reward_model, generator)``."""


class REEDHook(LoopHook):
    """Plugs a self-supervised task (REED's SPR by default) into the PEBBLE loop through
    :meth:`before_reward_update`, on the schedule of ``config`` (epochs, batch, optimiser,
    every n-th update, held-out split, optional frozen encoder)."""

    def __init__(
        self,
        config: REEDConfig,
        objective: str,
        reward_model: RewardEnsemble,
        generator: torch.Generator,
        task: str = "spr",
    ) -> None:
        if objective not in OBJECTIVES:
            raise ValueError(f"REED objective {objective!r}; valid choices: {', '.join(OBJECTIVES)}")
        network = reward_model.network
        if not hasattr(network, "shared_parameters"):
            raise TypeError("REED needs the SAF reward network (reward.network=saf)")
        self.config, self.objective, self.reward_model, self.network = config, objective, reward_model, network
        self.device = reward_model.device
        self.task: AuxiliaryTask = lookup(TASKS, "auxiliary task", task)(config, objective, reward_model, generator)
        self.heads = self.task.heads
        params = [*self.task.shared_parameters(network), *self.heads.parameters()]
        if config.optimizer == "sgd":
            self.optimizer: torch.optim.Optimizer = optim.sgd(params, lr=config.lr)
        else:
            self.optimizer = optim.adam(params, lr=config.lr)
        # The hand-written step where it applies (state SPR); None: autograd (the reference).
        self.analytic: AnalyticSPRStep | None = None
        if config.gradient == "analytic":
            self.analytic = AnalyticSPRStep.create(network, self.heads, objective, config.temperature, self.optimizer)
        self.updates = 0

    def _loss(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        if self.objective == "distillation":
            return distillation_loss(pred, target)
        return contrastive_loss(pred, target, temperature=self.config.temperature)

    def _set_shared_trainable(self, trainable: bool) -> None:
        for param in self.task.shared_parameters(self.network):
            param.requires_grad_(trainable)

    def before_reward_update(self, context: SessionContext) -> dict[str, float]:
        cfg, task = self.config, self.task
        self.updates += 1
        if (self.updates - 1) % cfg.every_n_updates:
            return {}
        started = time.perf_counter()
        self._set_shared_trainable(True)
        rng = context.rng
        # The dataset; on states it is gathered onto the device once, and each epoch permutes
        # it with one index_select per array, so a step only slices (the paper's batch of 12
        # makes per-step overhead dominant). Frames are gathered per batch.
        source = task.source(context.buffer, self.device)
        # A fixed split by buffer row (or block of rows): held-out rows are never trained on, at any update.
        is_held_out = held_out(source.buffer_rows, cfg.holdout_fraction, cfg.holdout_block)
        holdout, train = np.flatnonzero(is_held_out), np.flatnonzero(~is_held_out)

        self.network.train()
        self.heads.train()
        train_loss = torch.zeros((), device=self.device)
        steps = 0
        for _ in range(cfg.epochs):
            epoch = source.epoch(train[rng.permutation(len(train))])
            epoch_loss = torch.zeros((), device=self.device)
            epoch_steps = 0
            # A batch of one cannot be contrasted: a trailing batch smaller than 2 is dropped.
            for start in range(0, len(train) - 1, cfg.batch_size):
                batch = source.batch(epoch, start, start + cfg.batch_size)
                if self.analytic is not None and row_shards(self.network.num_members, len(batch[0]), self.device) == 1:
                    loss = self.analytic.step(*batch)
                else:  # the reference (and batches large enough for the sharded trunk)
                    pred, target = task.forward(self.network, batch)
                    loss = self._loss(pred, target)
                    self.optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    self.optimizer.step()
                epoch_loss += loss.detach()
                epoch_steps += 1
            if epoch_steps:
                train_loss, steps = epoch_loss / epoch_steps, steps + epoch_steps

        prefix = task.prefix
        metrics = {
            f"{prefix}/train_loss": float(train_loss),
            f"{prefix}/transitions": float(len(source)),
            f"{prefix}/steps": float(steps),
        }
        if len(holdout) >= 2:
            # Evenly spaced over the held-out set, scored in training-size batches: the losses
            # (NT-Xent grows with the batch at equal quality) and top-1 compare across updates.
            rows = holdout[np.unique(np.linspace(0, len(holdout) - 1, min(len(holdout), task.holdout_limit)).astype(np.int64))]
            size = max(2, cfg.batch_size)
            self.network.eval()
            # The heads stay in training mode: the image heads' BatchNorm running statistics
            # lag the batch statistics the task trains (and builds its targets) with by far
            # (momentum 0.1 over a few dozen steps an update), and nothing else reads them.
            # They are put back afterwards, so evaluating changes nothing. (The state heads
            # have no mode-dependent layers.)
            buffers = [b.detach().clone() for b in self.heads.buffers()]
            losses, top1, first = [], [], None
            with torch.no_grad():
                # Like training, a trailing batch of one row (nothing to contrast) is left out.
                for start in range(0, len(rows) - 1, size):
                    batch = source.rows(rows[start : start + size])
                    first = batch if first is None else first
                    pred, target = task.forward(self.network, batch)
                    losses.append(float(self._loss(pred, target)))
                    top1.append(top1_accuracy(pred, target))
                assert first is not None
                metrics[f"{prefix}/holdout_loss"] = sum(losses) / len(losses)
                metrics[f"{prefix}/holdout_top1"] = sum(top1) / len(top1)
                metrics.update(task.diagnostics(self.network, first))
                for buffer, saved in zip(self.heads.buffers(), buffers, strict=True):
                    buffer.copy_(saved)
        if cfg.freeze_encoder:
            self._set_shared_trainable(False)
        metrics[f"{prefix}/seconds"] = time.perf_counter() - started
        return metrics

    def state_dict(self) -> dict:
        state = {"heads": self.heads.state_dict(), "optimizer": self.optimizer.state_dict(), "updates": self.updates}
        if self.task.generator is not None:
            state["generator"] = self.task.generator.get_state()
        return state

    def load_state_dict(self, state: dict) -> None:
        # Adam keeps the given state tensors when dtype and device match: copy, never alias.
        state = copy.deepcopy(state)
        self.heads.load_state_dict(state["heads"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])
        if self.task.generator is not None:
            self.task.generator.set_state(state["generator"].cpu())
        if self.config.freeze_encoder and self.updates:
            self._set_shared_trainable(False)


def build_reed_hook(reward_model: RewardEnsemble, generator: torch.Generator, config: REEDConfig, *, task: str,
                    objective: str) -> REEDHook:
    """The registry's builder of the ``reed-*`` and ``image-aug-*`` auxiliary tasks
    (``reedrl.registry``, kind ``aux``): ``task`` and ``objective`` come with the name."""
    return REEDHook(config, objective, reward_model, generator, task=task)
