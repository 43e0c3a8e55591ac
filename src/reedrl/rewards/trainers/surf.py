"""SURF's reward update (Park et al., ICLR 2022): labelled pairs plus pseudo-labelled ones, on
temporal crops (BASELINES.md section 1, "Reward training"; [SURF]
``train_PEBBLE_semi_dataaug.py::learn_reward``, ``reward_model_semi_dataaug.py::semi_train_reward``).

Each of ``ceil(reward_update * N / labelled_batch)`` iterations (no early stop) takes one Adam
step over all members on the sum over members of

    CE(cropped labelled logits, label) + lambda_u * mean_U(CE(cropped unlabelled logits, y~) * keep)

where member e's labelled (unlabelled) minibatch is the next ``labelled_batch``
(``labelled_batch * mu``) indices of its own permutation of the labelled pairs (the pool), one
crop length per pair is shared by both segments with independent starts (fresh masks every
member, iteration and batch), and y~ / keep are member e's own pseudo-labels from its forward
pass on the un-augmented centre (``max p >= tau``), recomputed at every iteration.

The reference code computes r_hat on every stored step with gradient (``surf.rows=stored``,
:meth:`SURFRewardTrainer._cropped_logits`); the default ``surf.rows=needed``
(:meth:`SURFRewardTrainer._needed_logits`) computes it, with gradient, only on the crops' steps,
and without gradient on the centre steps outside an unlabelled pair's crops: the same losses and
gradients, with about 15% fewer products at the paper's [45, 55] crops of 60 steps.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch

from reedrl.data.unlabelled import UnlabelledPool
from reedrl.errors import ConfigError
from reedrl.nn import optim
from reedrl.rewards.ensemble import RewardEnsemble, RewardModelConfig
from reedrl.rewards.losses import preference_accuracy_counts
from reedrl.rewards.surf import (
    SURFConfig,
    confident_labels,
    pseudo_labels,
    temporal_crop_masks,
    unlabelled_loss,
)
from reedrl.rewards.trainer import micro_batch_pairs
from reedrl.utils.rng import require_generator

SegmentArrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""``(obs_1, act_1, obs_2, act_2)`` of stored pairs: ``(N, S, *obs_shape)``, ``(N, S, act_dim)``."""


class SURFRewardTrainer:
    """The ``surf`` reward trainer. It owns the :class:`UnlabelledPool` the feedback session
    fills (``pool``); ``train`` receives the pool's segments as ``unlabelled``.

    ``segment_length`` is l, the labelled centre; stored segments have ``S = l + 2 window``.
    """

    def __init__(
        self,
        ensemble: RewardEnsemble,
        config: RewardModelConfig,
        surf: SURFConfig,
        segment_length: int,
        rng: np.random.Generator,
        recent_episodes: int = 100,
    ) -> None:
        self.rng = require_generator(rng, "SURFRewardTrainer")
        self.ensemble, self.config, self.surf = ensemble, config, surf
        self.segment_length = segment_length
        self.stored_length = surf.stored_length(segment_length)
        # SURF: one Adam over all members at the reward lr (3e-4), as B-Pref's trainer.
        self.optimizer = optim.adam(ensemble.parameters(), lr=config.lr, betas=config.betas, weight_decay=config.weight_decay)
        self.pool = UnlabelledPool(surf.unlabelled_capacity, self.stored_length, recent_episodes)
        # Per-member permutations and cursors persist across iterations (and sessions, as the
        # reference's ``self.*_idx`` state), so each member walks its whole shuffled set.
        self._order: dict[str, np.ndarray] = {}
        self._cursor: dict[str, int] = {}

    @property
    def window(self) -> int:
        """w: steps stored on each side of the labelled centre."""
        return self.surf.window

    @property
    def unlabelled_per_query(self) -> int:
        """Uniform pairs the feedback session adds to ``pool`` per query (``surf.inv_label_ratio``)."""
        return self.surf.inv_label_ratio

    def train(
        self,
        obs_1: np.ndarray,
        act_1: np.ndarray,
        obs_2: np.ndarray,
        act_2: np.ndarray,
        labels: np.ndarray,
        batch_size: int | None = None,
        unlabelled: SegmentArrays | None = None,
    ) -> dict[str, float]:
        """One SURF reward update on P labelled stored pairs ``(P, S, ...)`` with labels ``(P,)``
        in [0, 1] and the unlabelled pool's pairs ``(U, S, ...)`` (None or U = 0: supervised
        crops only). ``batch_size`` is ignored: SURF's labelled batch is
        ``surf.labelled_batch`` (128, not M; set it to M for the paper's batch = M option).

        Metrics: ``reward/loss`` (mean per-member supervised CE over the iterations),
        ``reward/accuracy`` (members' mean accuracy on the labelled centres after training, as
        SURF's ``get_train_acc``), ``reward/epochs`` (iterations * labelled_batch / P),
        ``reward/num_pairs``, ``surf/iterations``, ``surf/unlabelled_pairs``,
        ``surf/unlabelled_loss`` and ``surf/pseudo_kept`` (share of unlabelled pairs whose
        pseudo-label was kept).
        """
        del batch_size
        surf, ensemble, device = self.surf, self.ensemble, self.ensemble.device
        labelled = self._device_pairs(obs_1, act_1, obs_2, act_2)
        if labels.shape != (labelled[0].shape[1],) or np.isnan(labels).any() or ((labels < 0) | (labels > 1)).any():
            raise ConfigError("labels: expected (P,) values in [0, 1] (skipped queries are not training data)")
        targets = torch.as_tensor(labels, dtype=torch.float32, device=device)
        num_pairs = targets.shape[0]
        pool = self._device_pairs(*unlabelled) if unlabelled is not None and len(unlabelled[0]) else None
        num_unlabelled = 0 if pool is None else pool[0].shape[1]
        iterations = surf.num_iterations(num_pairs)
        members = ensemble.num_members

        ensemble.train()
        sums = torch.zeros(3, device=device)  # supervised loss, unlabelled loss, kept share
        for _ in range(iterations):
            sums += self.iteration(labelled, targets, pool)
        sup_sum, unsup_sum, kept_sum = (sums / members * torch.tensor([1.0, 1.0, members], device=device)).tolist()
        accuracy = self._centre_accuracy(labelled, targets)
        steps = max(iterations, 1)
        return {
            "reward/loss": sup_sum / steps if iterations else float("nan"),
            "reward/accuracy": accuracy,
            "reward/epochs": iterations * min(surf.labelled_batch, num_pairs) / num_pairs,
            "reward/num_pairs": float(num_pairs),
            "surf/iterations": float(iterations),
            "surf/unlabelled_pairs": float(num_unlabelled),
            "surf/unlabelled_loss": unsup_sum / steps if pool is not None and iterations else float("nan"),
            "surf/pseudo_kept": kept_sum / steps if pool is not None and iterations else float("nan"),
        }

    def iteration(
        self,
        labelled: tuple[torch.Tensor, torch.Tensor],
        targets: torch.Tensor,
        pool: tuple[torch.Tensor, torch.Tensor] | None,
    ) -> torch.Tensor:
        """One Adam step (steps 1-6 of BASELINES.md section 1, "Reward training") on device
        pairs as :meth:`_device_pairs` stacks them; returns the detached ``[supervised loss,
        unlabelled loss, kept share]`` (losses summed over members), no host sync."""
        surf = self.surf
        num_pairs = targets.shape[0]
        device = targets.device
        # The draws in the reference order (labelled indices, their crops, unlabelled indices,
        # their crops) before any forward pass, so micro-batching cannot change them.
        index = self._next_indices("labelled", num_pairs, min(surf.labelled_batch, num_pairs))  # (E, b)
        masks = self._crop_masks(index)
        if pool is not None:
            size = pool[0].shape[1]
            u_index = self._next_indices("unlabelled", size, min(surf.labelled_batch * surf.mu, size))
            u_masks = self._crop_masks(u_index)
        sup_target = targets[torch.from_numpy(index).to(device)]  # (E, b)
        self.optimizer.zero_grad(set_to_none=True)
        # The supervised CE against [y, 1 - y] (0.5 = equal) is the masked loss with every pair kept.
        sup, _ = self._accumulate(labelled, index, masks, sup_target)
        unsup, kept = torch.zeros((), device=device), torch.zeros((), device=device)
        if pool is not None:
            unsup, kept = self._accumulate(pool, u_index, u_masks, None)
        self.optimizer.step()
        return torch.stack([sup, unsup, kept])

    def _accumulate(
        self,
        pairs: tuple[torch.Tensor, torch.Tensor],
        index: np.ndarray,
        masks: tuple[np.ndarray, np.ndarray],
        targets: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Backward of the masked CE on the cropped pairs ``index`` ``(E, b)``, in micro-batches
        (``reward.micro_batch_size`` pairs; 8 on CPU, as the BT trainer: the activations of a
        640-pair batch of 60-step segments leave every cache) whose per-member means are
        re-weighted to their share of the batch. ``targets`` ``(E, b)``: labels, every pair kept,
        weight 1; None: member e's own pseudo-labels from its per-step rewards on the
        un-augmented centre, kept at ``max p >= tau``, weight ``lambda_u``. Returns the detached
        loss and kept share."""
        surf, batch, device = self.surf, index.shape[1], self.ensemble.device
        loss_sum, kept_sum = torch.zeros((), device=device), torch.zeros((), device=device)
        micro = micro_batch_pairs(self.config, device, batch)
        for start in range(0, batch, micro):
            chunk = slice(start, min(start + micro, batch))
            crops = (masks[0][:, chunk], masks[1][:, chunk])
            if surf.rows == "stored":
                float_crops = tuple(torch.from_numpy(m).to(device, torch.float32) for m in crops)
                logits, (r1, r2) = self._cropped_logits(pairs, index[:, chunk], float_crops)  # type: ignore[arg-type]
                centre = None if targets is not None else pseudo_labels(r1, r2, surf.window, surf.tau)
            else:
                logits, returns = self._needed_logits(pairs, index[:, chunk], crops, centre=targets is None)
                centre = None if returns is None else confident_labels(returns, surf.tau)
            if targets is not None:
                labels, weight = targets[:, chunk], 1.0
                keep = torch.ones_like(labels, dtype=torch.bool)
            else:
                assert centre is not None
                (labels, keep), weight = centre, surf.lambda_u
            loss = unlabelled_loss(logits, labels, keep, weight)
            share = (chunk.stop - chunk.start) / batch
            (loss * share).backward()
            loss_sum += loss.detach() * share
            kept_sum += keep.float().mean() * share
        return loss_sum, kept_sum

    def _crop_masks(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fresh crops for the pairs ``index`` ``(E, b)``: bool masks ``(E, b, S)`` of each side."""
        members, batch = index.shape
        mask_1, mask_2 = temporal_crop_masks(members * batch, self.stored_length, self.segment_length, self.surf.crop_range, self.rng)
        return mask_1.reshape(members, batch, -1), mask_2.reshape(members, batch, -1)

    # ------------------------------------------------------------------ pieces
    def _device_pairs(self, obs_1: np.ndarray, act_1: np.ndarray, obs_2: np.ndarray, act_2: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """Stacked ``(2, N, S, *obs_shape)`` obs and ``(2, N, S, act_dim)`` actions on the device
        (frames stay uint8; the encoder scales each gathered batch)."""
        if obs_1.shape != obs_2.shape or act_1.shape != act_2.shape or obs_1.shape[:2] != act_1.shape[:2]:
            raise ConfigError(f"obs/act: mismatched shapes {obs_1.shape}, {act_1.shape}, {obs_2.shape}, {act_2.shape}")
        if obs_1.shape[0] == 0:
            raise ConfigError("labels: no labelled pairs to train on")
        if obs_1.shape[1] != self.stored_length:
            raise ConfigError(
                f"SURF: stored segments must have l + 2 * surf.window = {self.stored_length} steps, got {obs_1.shape[1]}"
            )
        dtype = np.uint8 if obs_1.dtype == np.uint8 else np.float32
        device = self.ensemble.device
        obs = torch.from_numpy(np.stack([obs_1, obs_2]).astype(dtype, copy=False)).to(device)
        act = torch.from_numpy(np.stack([act_1, act_2]).astype(np.float32, copy=False)).to(device)
        return obs, act

    def _next_indices(self, key: str, size: int, batch: int) -> np.ndarray:
        """Member e's next ``batch`` indices of its own permutation of ``range(size)``, ``(E, b)``;
        the permutation is redrawn when it runs out (or the set changed size) and a short
        tail batch is taken as it is (SURF slices ``perm[start:end]``)."""
        order = self._order.get(key)
        if order is None or order.shape[1] != size or self._cursor[key] >= size:
            members = self.ensemble.num_members
            order = self.rng.permuted(np.broadcast_to(np.arange(size), (members, size)), axis=1)
            self._order[key], self._cursor[key] = order, 0
        start = self._cursor[key]
        self._cursor[key] = start + batch
        return order[:, start : start + batch]

    def _cropped_logits(
        self, pairs: tuple[torch.Tensor, torch.Tensor], index: np.ndarray, masks: tuple[torch.Tensor, torch.Tensor]
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Member e's per-step rewards on its pairs ``index[e]`` and the sums under their crop
        ``masks`` ``(E, b, S)``: logits ``(E, b, 2)`` and per-step rewards ``(E, b, S)`` of each side."""
        obs, act = pairs
        members, batch = index.shape
        stored = self.stored_length
        rows = torch.from_numpy(np.concatenate([index, index], axis=1)).to(obs.device)  # (E, 2b)
        side = torch.cat([torch.zeros(batch, dtype=torch.long), torch.ones(batch, dtype=torch.long)]).to(obs.device)
        seg_obs, seg_act = obs[side, rows], act[side, rows]  # (E, 2b, S, ...)
        step_rewards = self.ensemble.members_forward(
            seg_obs.reshape(members, 2 * batch * stored, *seg_obs.shape[3:]),
            seg_act.reshape(members, 2 * batch * stored, -1),
        ).reshape(members, 2 * batch, stored)
        r1, r2 = step_rewards[:, :batch], step_rewards[:, batch:]
        logits = torch.stack([(r1 * masks[0]).sum(-1), (r2 * masks[1]).sum(-1)], dim=-1)
        return logits, (r1, r2)

    def _needed_logits(
        self, pairs: tuple[torch.Tensor, torch.Tensor], index: np.ndarray, crops: tuple[np.ndarray, np.ndarray], centre: bool
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """:meth:`_cropped_logits` computing only the steps a loss reads: member e's rewards,
        with gradient, on the steps of its crops ``crops`` (bool ``(E, b, S)`` of each side) of
        its pairs ``index[e]``, summed per crop into logits ``(E, b, 2)``; with ``centre``, also
        its centre returns ``(E, b, 2)`` (detached), the crop's steps inside the centre plus the
        centre steps outside the crop, computed without gradient (None without ``centre``)."""
        obs, act = pairs
        members, batch = index.shape
        stored, window = self.stored_length, self.surf.window
        segments = 2 * batch  # side 1's pairs, then side 2's, as _cropped_logits stacks them
        # Flat row (in obs viewed as (2 N S, ...)) of step 0 of each segment, (E, 2b).
        first_rows = np.concatenate([index, index + obs.shape[1]], axis=1) * stored
        flat_obs, flat_act = obs.reshape(-1, *obs.shape[3:]), act.reshape(-1, act.shape[-1])
        selected = np.concatenate(crops, axis=1)  # (E, 2b, S)
        rows, segment, steps = self._packed_rows(selected, first_rows)
        rewards = self.ensemble.members_forward(flat_obs[rows], flat_act[rows])  # (E, T)
        logits = self._segment_sums(rewards, segment, segments)
        if not centre:
            return logits, None
        in_centre = ((steps >= window) & (steps < stored - window)).to(rewards.dtype)
        returns = self._segment_sums(rewards.detach() * in_centre, segment, segments)
        in_centre_steps = np.zeros(stored, dtype=bool)
        in_centre_steps[window : stored - window] = True
        rest = in_centre_steps & ~selected
        if rest.any():
            rows, segment, _ = self._packed_rows(rest, first_rows)
            with torch.no_grad():
                returns = returns + self._segment_sums(self.ensemble.members_forward(flat_obs[rows], flat_act[rows]), segment, segments)
        return logits, returns

    def _packed_rows(self, selected: np.ndarray, first_rows: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Member e's selected steps (bool ``(E, G, S)`` over its G segments, whose step 0 is flat
        row ``first_rows[e, g]``) packed into equal-length rows ``(E, T)``: flat row, segment and
        step of each. A member with fewer than T steps is padded with row 0 of segment G (a
        dropped slot) and step -1."""
        members, groups, _ = selected.shape
        counts = selected.reshape(members, -1).sum(axis=1)
        width = int(counts.max())
        rows = np.zeros((members, width), dtype=np.int64)
        segment = np.full((members, width), groups, dtype=np.int64)
        steps = np.full((members, width), -1, dtype=np.int64)
        for member in range(members):
            group, step = np.nonzero(selected[member])
            rows[member, : group.size] = first_rows[member, group] + step
            segment[member, : group.size], steps[member, : group.size] = group, step
        device = self.ensemble.device
        return tuple(torch.from_numpy(a).to(device) for a in (rows, segment, steps))  # type: ignore[return-value]

    @staticmethod
    def _segment_sums(rewards: torch.Tensor, segment: torch.Tensor, segments: int) -> torch.Tensor:
        """Per-row rewards ``(E, T)`` summed per segment id (slot ``segments`` dropped), as
        ``(E, b, 2)`` pairs of the first ``b`` and the next ``b`` segments."""
        sums = rewards.new_zeros(rewards.shape[0], segments + 1).scatter_add(1, segment, rewards)
        batch = segments // 2
        return torch.stack([sums[:, :batch], sums[:, batch:segments]], dim=-1)

    @torch.no_grad()
    def _centre_accuracy(self, labelled: tuple[torch.Tensor, torch.Tensor], targets: torch.Tensor) -> float:
        """Mean over members of the accuracy on the labelled pairs' centres (nan: no decisive label)."""
        obs, act = labelled
        w, stored = self.surf.window, self.stored_length
        returns = [self.ensemble.segment_returns(obs[k][:, w : stored - w], act[k][:, w : stored - w]) for k in (0, 1)]
        correct, decisive = preference_accuracy_counts(returns[0], returns[1], targets)
        return float((correct / decisive).mean()) if float(decisive.sum()) > 0 else float("nan")

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """Optimiser, the crop/shuffle rng, the members' permutations and the unlabelled pool."""
        return {
            "optimizer": self.optimizer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "order": {k: v.copy() for k, v in self._order.items()},
            "cursor": dict(self._cursor),
            "pool": self.pool.state_dict(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        # Optimizer.load_state_dict keeps same-device tensors by reference: copy, so a live
        # trainer's state_dict does not tie two trainers' Adam moments together.
        state = copy.deepcopy(state)
        self.optimizer.load_state_dict(state["optimizer"])
        self.rng.bit_generator.state = state["rng"]
        self._order = {k: np.asarray(v).copy() for k, v in state["order"].items()}
        self._cursor = {k: int(v) for k, v in state["cursor"].items()}
        self.pool.load_state_dict(state["pool"])
