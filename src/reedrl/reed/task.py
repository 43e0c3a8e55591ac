"""The REED schedule: train the SPR task on the replay buffer before reward updates.

Paper Alg. 1: every feedback session, before queries are selected, the SPR network (which
shares the state encoder, action encoder and state-action trunk with each reward member) is
trained on all buffered (s_t, a_t, s_{t+k}); the reward members then train on preferences
from those shared modules. The modules are shared objects, so nothing is copied.
"""

from __future__ import annotations

import copy
import time

import numpy as np
import torch

from reedrl.algorithms.hooks import LoopHook, SessionContext
from reedrl.reed.config import OBJECTIVES, REEDConfig
from reedrl.reed.diagnostics import collapse_metrics
from reedrl.reed.losses import contrastive_loss, distillation_loss
from reedrl.reed.spr import SPRHeads, spr_forward
from reedrl.rewards import RewardEnsemble

HOLDOUT_EVAL_LIMIT = 8192
"""Held-out transitions scored per update (the metric needs no more)."""


class REEDHook(LoopHook):
    """Plugs REED into the PEBBLE loop through :meth:`before_reward_update`."""

    def __init__(
        self, config: REEDConfig, objective: str, reward_model: RewardEnsemble, generator: torch.Generator
    ) -> None:
        if objective not in OBJECTIVES:
            raise ValueError(f"REED objective {objective!r}; valid choices: {', '.join(OBJECTIVES)}")
        network = reward_model.network
        if not hasattr(network, "shared_parameters"):
            raise TypeError("REED needs the SAF reward network (reward.network=saf)")
        self.config, self.objective, self.reward_model, self.network = config, objective, reward_model, network
        self.device = reward_model.device
        self.heads = SPRHeads(
            reward_model.num_members,
            reward_model.config.hidden_units,
            reward_model.config.state_embed_size,
            config.comparison_units,
            prediction_head=objective == "distillation",
            generator=generator,
        ).to(self.device)
        params = [*network.shared_parameters(), *self.heads.parameters()]
        if config.optimizer == "sgd":
            self.optimizer: torch.optim.Optimizer = torch.optim.SGD(params, lr=config.lr)
        else:
            self.optimizer = torch.optim.Adam(params, lr=config.lr)
        self.updates = 0

    def _loss(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        if self.objective == "distillation":
            return distillation_loss(pred, target)
        return contrastive_loss(pred, target, temperature=self.config.temperature)

    def _set_shared_trainable(self, trainable: bool) -> None:
        for param in self.network.shared_parameters():
            param.requires_grad_(trainable)

    def before_reward_update(self, context: SessionContext) -> dict[str, float]:
        cfg = self.config
        self.updates += 1
        if (self.updates - 1) % cfg.every_n_updates:
            return {}
        started = time.perf_counter()
        self._set_shared_trainable(True)
        buffer, rng = context.buffer, context.rng
        index, target_index = buffer.future_pairs(cfg.k)
        if cfg.max_transitions is not None and len(index) > cfg.max_transitions:
            index, target_index = index[-cfg.max_transitions :], target_index[-cfg.max_transitions :]
        order = rng.permutation(len(index))
        num_holdout = int(round(cfg.holdout_fraction * len(order)))
        holdout, train = order[:num_holdout], order[num_holdout:]

        def t(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(x, device=self.device)

        # Gather the SPR dataset once; each epoch permutes it with one index_select per array,
        # so a step only slices (the paper's batch of 12 makes per-step overhead dominant).
        data = (t(buffer.obs[index]), t(buffer.actions[index]), t(buffer.next_obs[target_index]))

        def rows_of(rows: np.ndarray) -> tuple[torch.Tensor, ...]:
            picked = torch.as_tensor(rows, device=self.device)
            return tuple(x.index_select(0, picked) for x in data)

        self.network.train()
        self.heads.train()
        train_loss = torch.zeros((), device=self.device)
        steps = 0
        for _ in range(cfg.epochs):
            epoch = rows_of(train[rng.permutation(len(train))])
            epoch_loss = torch.zeros((), device=self.device)
            epoch_steps = 0
            # A batch of one cannot be contrasted: a trailing batch smaller than 2 is dropped.
            for start in range(0, len(train) - 1, cfg.batch_size):
                batch = tuple(x[start : start + cfg.batch_size] for x in epoch)
                pred, target = spr_forward(self.network, self.heads, *batch)
                loss = self._loss(pred, target)
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                self.optimizer.step()
                epoch_loss += loss.detach()
                epoch_steps += 1
            if epoch_steps:
                train_loss, steps = epoch_loss / epoch_steps, steps + epoch_steps

        metrics = {
            "reed/train_loss": float(train_loss),
            "reed/transitions": float(len(index)),
            "reed/steps": float(steps),
        }
        if len(holdout) >= 2:
            obs, actions, next_obs = rows_of(holdout[:HOLDOUT_EVAL_LIMIT])
            self.network.eval()
            self.heads.eval()
            with torch.no_grad():
                metrics["reed/holdout_loss"] = float(self._loss(*spr_forward(self.network, self.heads, obs, actions, next_obs)))
                metrics.update(collapse_metrics(self.network, obs, next_obs))
        if cfg.freeze_encoder:
            self._set_shared_trainable(False)
        metrics["reed/seconds"] = time.perf_counter() - started
        return metrics

    def state_dict(self) -> dict:
        return {"heads": self.heads.state_dict(), "optimizer": self.optimizer.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        # Adam keeps the given state tensors when dtype and device match: copy, never alias.
        state = copy.deepcopy(state)
        self.heads.load_state_dict(state["heads"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])
        if self.config.freeze_encoder and self.updates:
            self._set_shared_trainable(False)
