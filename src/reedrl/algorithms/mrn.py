"""MRN (Liu et al., NeurIPS 2022): the reward model also learns from a bilevel "meta" step.

PEBBLE runs unchanged (Bradley-Terry reward training, relabelling), and in addition, every
``num_meta_steps`` environment steps after the unsupervised phase while feedback remains, that
step's SAC update is replaced by a bilevel update (BASELINES.md section 2, [MRN]
``train_MRN.py::bilevel_update``) -- once at least one query is labelled; while every query so
far was skipped such a step keeps its plain SAC update:

1. inner: one plain-SGD step of a copy of the critic on the soft Bellman error, with the
   reward ``r_hat(s, a)`` kept in the graph, so the stepped critic is a function of r_hat;
2. outer: the stepped critic's twin Q values at the first step ``(s_0, a_0)`` of each recent
   labelled pair are read as Bradley-Terry logits and scored against the labels; the reward
   model's optimiser steps on that loss, which reaches r_hat through the inner step;
3. a normal SAC update on the same batch with the updated (detached) reward follows.

This module holds the pure parts, :func:`outer_loss` (steps 1-2, a loss the caller
back-propagates into the reward model) and :func:`bilevel_due` (the schedule), and
:class:`BilevelUpdate`, the component the PEBBLE loop calls (``reward_trainer=mrn``); the loop
then runs the normal SAC update on the returned batch and relabels its buffer.
"""

from __future__ import annotations

import dataclasses
import numbers
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.func import functional_call

from reedrl.errors import ConfigError

if TYPE_CHECKING:
    from reedrl.agents.sac import SACAgent, SACConfig
    from reedrl.algorithms.config import PebbleConfig
    from reedrl.data.preferences import PreferenceDataset
    from reedrl.data.transitions import TransitionBatch
    from reedrl.rewards.ensemble import RewardEnsemble


@dataclass(frozen=True)
class MRNConfig:
    """MRN's own hyper-parameters (BASELINES.md section 2). The inner step's learning rate is
    ``sac.critic_lr`` and its batch ``sac.batch_size`` (MRN: ``agent.params.critic_lr``, the
    agent's batch); the reward optimiser is the reward ensemble's own Adam."""

    num_meta_steps: int = 5000
    """Environment steps between bilevel updates. 5000 is MRN's ``config/train_MRN.yaml``
    default and the paper's (2°) cheetah value; per task (2°, BASELINES.md section 2): 1000
    walker, 3000 quadruped, 5000 cheetah, hammer, button press, drawer open, window open;
    10000 door open, sweep into (MRN README: 1000 walker, 10000 door open)."""
    outer_weight: float = 0.1
    """Weight of the outer loss on the reward model (MRN ``config/train_MRN.yaml``
    ``outer_weight``; ``train_MRN.py`` L239)."""
    outer_pairs: int | None = None
    """Most recent labelled pairs the outer loss reads; None = M, ``pebble.queries_per_session``
    (MRN reads the last ``reward_batch`` = M rows of its label ring, ``train_MRN.py`` L224)."""

    def __post_init__(self) -> None:
        if not _is_int(self.num_meta_steps) or self.num_meta_steps < 1:
            raise ConfigError(f"mrn.num_meta_steps must be a positive integer, got {self.num_meta_steps!r}")
        if isinstance(self.outer_weight, bool) or not isinstance(self.outer_weight, (int, float)) or not self.outer_weight > 0:
            raise ConfigError(f"mrn.outer_weight must be a positive number, got {self.outer_weight!r}")
        if self.outer_pairs is not None and (not _is_int(self.outer_pairs) or self.outer_pairs < 1):
            raise ConfigError(f"mrn.outer_pairs must be a positive integer or None, got {self.outer_pairs!r}")


def bilevel_due(step: int, num_meta_steps: int, seed_plus_unsup: int, total_feedback: int, max_feedback: int) -> bool:
    """Whether environment step ``step``'s SAC update is replaced by MRN's bilevel update.

    ``step`` is the loop's 0-based environment step (the index the PEBBLE loop updates at,
    before stepping the environment); ``seed_plus_unsup`` = ``num_seed_steps +
    num_unsup_steps`` (the critic-reset step); ``total_feedback`` the queries asked so far,
    counted after any feedback session on this same step (MRN runs that session first).

    Condition, exactly MRN's (``train_MRN.py::run``, the ``elif step > num_seed_steps +
    num_unsup_steps`` branch, BASELINES.md section 2 "L413")::

        step > seed_plus_unsup and step % num_meta_steps == 0 and total_feedback < max_feedback

    The phase is the *absolute* step, not ``step - seed_plus_unsup``: the two agree whenever
    ``num_meta_steps`` divides ``seed_plus_unsup`` (10000 with every published value but
    quadruped's 3000, whose meta steps fall at 12000, 15000, ... rather than 13000, 16000).
    The critic-reset step itself (``step == seed_plus_unsup``) is never a meta step, even when
    it is a multiple: MRN's reset branch runs the reset updates there instead.
    """
    for name, value, low in (
        ("step", step, 0),
        ("num_meta_steps", num_meta_steps, 1),
        ("seed_plus_unsup", seed_plus_unsup, 0),
        ("total_feedback", total_feedback, 0),
        ("max_feedback", max_feedback, 0),
    ):
        if not _is_int(value) or value < low:
            kind = "a positive" if low == 1 else "a non-negative"
            raise ConfigError(f"bilevel_due: {name} must be {kind} integer, got {value!r}")
    return step > seed_plus_unsup and step % num_meta_steps == 0 and total_feedback < max_feedback


def outer_loss(
    critic: nn.Module,
    critic_lr: float,
    obs: torch.Tensor,
    act: torch.Tensor,
    rewards: torch.Tensor,
    not_done: torch.Tensor,
    target_v: torch.Tensor,
    first_obs_1: torch.Tensor,
    first_act_1: torch.Tensor,
    first_obs_2: torch.Tensor,
    first_act_2: torch.Tensor,
    labels: torch.Tensor,
    outer_weight: float,
    discount: float,
) -> torch.Tensor:
    """MRN's outer loss: preference cross-entropy of the critic after one differentiable SGD step.

    Shapes: obs ``(B, obs_dim)``, act ``(B, act_dim)``; rewards, not_done, target_v ``(B, 1)``
    as in :class:`~reedrl.data.transitions.TransitionBatch`; first_obs_k ``(P, obs_dim)``,
    first_act_k ``(P, act_dim)`` the first state and stored action of segment k of each pair;
    labels ``(P,)`` float in [0, 1] (1.0 first preferred, 0.0 second, 0.5 equal). ``critic``
    is SAC's twin critic as :class:`~reedrl.agents.sac.SACAgent` builds it: called on
    ``cat([obs, act], -1)`` it returns ``(2, N, 1)``. Returns a scalar.

    - inner target ``y = rewards + not_done * discount * target_v``; ``target_v`` = min target
      Q(s', a') - alpha log pi(a'|s'), a' ~ pi(s'), computed by the caller and detached here
      (MRN detaches it too). ``not_done`` is the *bootstrap* mask: pass
      ``TransitionBatch.not_terminated``, which stays 1 at time-limit truncation, as SAC's own
      update does. MRN passes ``not_done``, which is 0 there, unlike its SAC update
      (BASELINES.md section 2, item 3: a fault not reproduced).
    - inner loss = MSE(Q1(s, a), y) + MSE(Q2(s, a), y), each a mean over the batch: the
      reduction of :func:`reedrl.agents.sac.critic_loss` and of MRN's two ``F.mse_loss``.
    - ``theta' = theta - critic_lr * grad`` with the graph kept (plain SGD: MRN's
      ``MetaOptim.meta_step`` ignores the Adam moments it loads), so theta' depends on rewards.
    - outer loss = ``outer_weight * (CE_1 + CE_2)``, CE_k the mean over the P pairs of the
      cross-entropy of logits ``[Qk'(s0, a0 of segment 1), Qk'(s0, a0 of segment 2)]`` against
      the soft target ``[label, 1 - label]``: both heads, no min; 0.5 is a 0.5/0.5 target.
      Only the first step of each segment is scored -- MRN's code's choice (its paper's outer
      equation was not available to check).

    The step is taken on detached copies of the critic's parameters (MRN steps a fresh critic
    instance holding the current weights): the critic's weights, and their ``.grad``, are left
    untouched, and the loss back-propagates into ``rewards`` (and whatever produced them) only.
    """
    _check_shapes(obs, act, rewards, not_done, target_v, first_obs_1, first_act_1, first_obs_2, first_act_2, labels)
    if not critic_lr > 0:
        raise ValueError(f"outer_loss: critic_lr must be positive, got {critic_lr}")
    if not 0 <= discount <= 1:
        raise ValueError(f"outer_loss: discount must be in [0, 1], got {discount}")
    if not outer_weight >= 0:
        raise ValueError(f"outer_loss: outer_weight must be >= 0, got {outer_weight}")
    # One host sync per meta step (every >= 1000 env steps): a nan label is a skipped query
    # that slipped in and would turn the whole reward update into nan.
    if not bool(((labels >= 0) & (labels <= 1)).all()):
        raise ValueError("outer_loss: labels must lie in [0, 1] (nan = skipped query, not training data)")

    # ------------------------------------------------------------------ inner step
    # Fresh leaves sharing the critic's storage: gradients stop here instead of accumulating
    # in critic.parameters(), and the update below builds new tensors, never writing in place.
    params = {name: p.detach().requires_grad_(True) for name, p in critic.named_parameters()}
    y = rewards + not_done * discount * target_v.detach()  # (B, 1), differentiable in rewards
    q = functional_call(critic, params, (torch.cat([obs, act], dim=-1),))  # (2, B, 1)
    if q.dim() != 3 or q.shape[0] != 2 or q.shape[2] != 1:
        raise ValueError(f"outer_loss: the critic must return (2, B, 1) twin Q values, got {tuple(q.shape)}")
    inner = (q - y).square().mean(dim=(1, 2)).sum()  # mse(Q1) + mse(Q2), as sac.critic_loss
    grads = torch.autograd.grad(inner, list(params.values()), create_graph=True)
    stepped = {name: p - critic_lr * g for (name, p), g in zip(params.items(), grads, strict=True)}

    # ------------------------------------------------------------------ outer loss
    pairs = labels.shape[0]
    # Both segments' first steps in one forward: rows [0, P) segment 1, [P, 2P) segment 2.
    first = torch.cat(
        [torch.cat([first_obs_1, first_act_1], dim=-1), torch.cat([first_obs_2, first_act_2], dim=-1)], dim=0
    )
    q_first = functional_call(critic, stepped, (first,))[..., 0]  # (2, 2P)
    logits = torch.stack([q_first[:, :pairs], q_first[:, pairs:]], dim=-1)  # (2 heads, P, 2 segments)
    target = torch.stack([labels, 1 - labels], dim=-1).to(logits.dtype)  # (P, 2)
    cross_entropy = -(target * F.log_softmax(logits, dim=-1)).sum(dim=-1).mean(dim=-1)  # (2,) per head
    return outer_weight * cross_entropy.sum()


def _check_shapes(
    obs: torch.Tensor,
    act: torch.Tensor,
    rewards: torch.Tensor,
    not_done: torch.Tensor,
    target_v: torch.Tensor,
    first_obs_1: torch.Tensor,
    first_act_1: torch.Tensor,
    first_obs_2: torch.Tensor,
    first_act_2: torch.Tensor,
    labels: torch.Tensor,
) -> None:
    if obs.dim() != 2 or act.dim() != 2 or act.shape[0] != obs.shape[0]:
        raise ValueError(f"outer_loss: obs and act must be (B, obs_dim) and (B, act_dim), got {tuple(obs.shape)}, {tuple(act.shape)}")
    batch, obs_dim, act_dim = obs.shape[0], obs.shape[1], act.shape[1]
    for name, tensor in (("rewards", rewards), ("not_done", not_done), ("target_v", target_v)):
        if tuple(tensor.shape) != (batch, 1):
            raise ValueError(f"outer_loss: {name} must be ({batch}, 1), got {tuple(tensor.shape)}")
    if labels.dim() != 1 or labels.shape[0] < 1:
        raise ValueError(f"outer_loss: labels must be (P,) with P >= 1, got {tuple(labels.shape)}")
    pairs = labels.shape[0]
    for name, tensor, dim in (
        ("first_obs_1", first_obs_1, obs_dim),
        ("first_act_1", first_act_1, act_dim),
        ("first_obs_2", first_obs_2, obs_dim),
        ("first_act_2", first_act_2, act_dim),
    ):
        if tuple(tensor.shape) != (pairs, dim):
            raise ValueError(f"outer_loss: {name} must be ({pairs}, {dim}), got {tuple(tensor.shape)}")


def _is_int(value: object) -> bool:
    """An integer that is not a bool (numpy integers register as ``numbers.Integral``)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


class _HasOptimizer(Protocol):
    optimizer: torch.optim.Optimizer


class BilevelUpdate:
    """MRN's bilevel step as a PEBBLE loop component (BASELINES.md section 2, ``bilevel_update``).

    ``reward_trainer``: the Bradley-Terry trainer whose Adam (``optimizer``, the reward ensemble's,
    lr ``reward.lr``) takes the outer step, as MRN's ``reward_model.opt``. The outer pairs are the
    ``mrn.outer_pairs`` (None: M) most recent labelled queries of ``preferences``.
    """

    def __init__(
        self,
        config: MRNConfig,
        schedule: PebbleConfig,
        sac: SACConfig,
        reward_model: RewardEnsemble,
        reward_trainer: _HasOptimizer,
        preferences: PreferenceDataset,
    ) -> None:
        self.config, self.schedule, self.sac = config, schedule, sac
        self.reward_model, self.reward_trainer, self.preferences = reward_model, reward_trainer, preferences
        self.outer_pairs = config.outer_pairs or schedule.queries_per_session

    def due(self, step: int, feedback_used: int) -> bool:
        """Whether ``step``'s SAC update is the bilevel one: :func:`bilevel_due`, and at least one
        labelled query in ``preferences``. With none (every query so far skipped) the step is not
        due, so the loop runs its plain SAC update there and no relabel."""
        if not bilevel_due(step, self.config.num_meta_steps, self.schedule.first_session_step, feedback_used,
                           self.schedule.feedback):
            return False
        # The outer loss needs a pair to score (outer_loss rejects P = 0); skipped queries are no
        # training data (MRN's code would read unwritten rows of its label ring here, see
        # PreferenceDataset.latest_labelled). num_labelled is a stored count: no cost per step.
        # Checked here rather than in update(), so the loop's after-step (a relabel with an
        # unchanged reward, forced metrics) is skipped too and the step is exactly a plain one.
        return self.preferences.num_labelled > 0

    def update(self, agent: SACAgent, batch: TransitionBatch) -> tuple[dict[str, float], TransitionBatch]:
        """One outer step of the reward model on ``batch``; returns ``mrn/*`` metrics and the
        batch with its rewards moved by the change of r_hat (the SAC update that follows trains
        on the updated reward, MRN L249).

        The inner reward is ``r_hat(s, a) + (batch.rewards - r_hat(s, a).detach())``: equal to
        what SAC trains on (r_hat as last relabelled, plus RUNE's weighted bonus when one is on),
        differentiable through r_hat only. Needs at least one labelled query in ``preferences``
        (``outer_loss`` raises on none); :meth:`due` is False until there is one.
        """
        device = batch.obs.device
        obs_1, act_1, obs_2, act_2, labels = self.preferences.latest_labelled(self.outer_pairs)

        def first(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(x[:, 0], dtype=torch.float32, device=device)

        with torch.no_grad():
            alpha = agent.log_alpha.exp()
            next_actions, next_log_prob = agent.actor.sample(batch.next_obs, agent.generator)
            target_q = agent.critic_target(torch.cat([batch.next_obs, next_actions], dim=-1)).amin(dim=0)
            target_v = target_q - alpha * next_log_prob  # (B, 1)
        self.reward_model.train()
        r_hat = self.reward_model.members_forward(batch.obs, batch.actions).mean(dim=0).unsqueeze(-1)  # (B, 1)
        rewards = r_hat + (batch.rewards - r_hat.detach())
        loss = outer_loss(
            agent.critic, self.sac.critic_lr, batch.obs, batch.actions, rewards,
            batch.not_terminated,  # the bootstrap mask (1 at time-limit truncation): MRN's not_done is a fault
            target_v, first(obs_1), first(act_1), first(obs_2), first(act_2),
            torch.as_tensor(labels, dtype=torch.float32, device=device), self.config.outer_weight, self.sac.discount,
        )
        optimizer = self.reward_trainer.optimizer
        optimizer.zero_grad(set_to_none=True)
        loss.backward(inputs=list(self.reward_model.parameters()))
        optimizer.step()
        with torch.no_grad():
            r_new = self.reward_model.members_forward(batch.obs, batch.actions).mean(dim=0).unsqueeze(-1)
        moved = dataclasses.replace(batch, rewards=batch.rewards + (r_new - r_hat.detach()))
        return {"mrn/outer_loss": float(loss.detach()), "mrn/outer_pairs": float(len(labels))}, moved
