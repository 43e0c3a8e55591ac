"""The training loop: PEBBLE (Lee et al. 2021, Alg. 2; paper Alg. 1) and SAC on ground truth.

``algo=sac`` is the same loop with no unsupervised phase and no feedback: the agent trains on
the environment's reward. ``algo=pebble`` follows SPEC.md's timeline:

1. ``num_seed_steps`` uniform-random actions;
2. ``num_unsup_steps`` of SAC on the state-entropy intrinsic reward;
3. first feedback session (uniform sampler), reward training, relabel of the whole buffer,
   critic reset and ``reset_updates`` updates in place of that step's one (B-Pref
   ``update_after_reset``: actor and target on the schedules of their own index);
4. a session every ``session_every`` (K) steps while feedback remains, each followed by a
   relabel; SAC trains on r_hat throughout. With MRN (``reward_trainer=mrn``), every
   ``mrn.num_meta_steps`` steps while feedback remains the reward model first takes MRN's
   bilevel step on that step's batch (:class:`reedrl.algorithms.mrn.BilevelUpdate`), then SAC
   updates on the same batch and the buffer is relabelled.

A pixel reward model (``reward.obs=pixels``) sees a frame of every buffered observation:
the loop renders one after each reset and each step (the policy still acts on state), and the
buffer keeps each once (:class:`reedrl.data.frames.FrameStore`).

Checkpoints are taken at episode boundaries only, so a resumed run restarts from a fresh
``reset`` whose seed depends on the episode index: the continuation is exactly the run that
was interrupted. Labels given after the last checkpoint are in the durable preference log and
are reused, never asked again.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from reedrl.agents import SACAgent, StateEntropyReward
from reedrl.algorithms.evaluation import evaluate_policy, maybe_evaluate
from reedrl.algorithms.hooks import LoopHook, RewardTrainer
from reedrl.algorithms.mrn import BilevelUpdate
from reedrl.algorithms.session import FeedbackSession, session_for
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.replay import ReplayBuffer
from reedrl.data.transitions import TransitionBatch
from reedrl.experiments.config import RunConfig
from reedrl.queries.base import QuerySampler
from reedrl.rewards import RewardEnsemble
from reedrl.rewards.rune import RuneBonus
from reedrl.teachers.base import Teacher
from reedrl.utils.clock import LoopClock
from reedrl.utils.rng import derive_seed


@dataclass
class LoopState:
    """Counters of the loop; saved in every checkpoint."""

    step: int = 0
    episode: int = 0
    sessions: int = 0
    feedback_used: int = 0
    feedback_labelled: int = 0
    evaluations: int = 0
    last_checkpoint_step: int = 0
    reward_accuracy: float = math.nan
    last_eval_return: float = math.nan
    last_eval_success: float = math.nan
    wall_time: float = 0.0
    """Seconds of wall clock in the loop, resumes included (``reedrl.utils.clock.LoopClock``)."""
    cpu_time: float = 0.0
    """Process CPU seconds in the loop, resumes included; NaN when resumed from a checkpoint
    that did not record it."""


@dataclass
class LoopComponents:
    """Everything the loop composes. Preference parts are None for ``algo=sac``."""

    config: RunConfig
    env: gym.Env
    eval_env: gym.Env
    agent: SACAgent
    buffer: ReplayBuffer
    device: torch.device
    rngs: dict[str, np.random.Generator]
    entropy: StateEntropyReward | None = None
    reward_model: RewardEnsemble | None = None
    reward_trainer: RewardTrainer | None = None
    teacher: Teacher | None = None
    sampler: QuerySampler | None = None
    preferences: PreferenceDataset | None = None
    hooks: list[LoopHook] = field(default_factory=list)
    bonus: RuneBonus | None = None
    """Exploration bonus on r_hat (``bonus=rune``): the buffer stores it per transition and
    batches train on ``r_hat + bonus.weight(step) * bonus``."""
    bilevel: BilevelUpdate | None = None
    """MRN's bilevel step (``reward_trainer=mrn``), run in place of its due steps' plain update."""
    frozen_reward: RewardEnsemble | None = None
    """Reward reuse (``algo=sac`` with ``reward_from``): SAC trains on this frozen r_hat."""
    render_frame: Callable[[gym.Env], np.ndarray] | None = None
    """Renders the training env's current state as a uint8 frame, when the reward model sees
    frames (``reward.obs=pixels``); None otherwise."""
    capture_state: Callable[[gym.Env], np.ndarray] | None = None
    """Reads the training env's simulator state, stored with each transition, when queries are
    shown to a person as clips (``pebble.teacher=human``); None otherwise."""

    @property
    def learns_reward(self) -> bool:
        return self.config.algo == "pebble"


Callback = Callable[[str, LoopState, dict[str, Any]], None]
"""Called with an event name (``step``, ``episode``, ``eval``, ``session``, ``checkpoint``, and
``update`` with the SAC metrics every ``update_metrics_every`` steps)."""


class PebbleLoop:
    """Runs the loop over :class:`LoopComponents`; the state is in :attr:`state`."""

    def __init__(
        self, parts: LoopComponents, state: LoopState, callback: Callback, update_metrics_every: int = 1000
    ) -> None:
        self.parts, self.state, self.emit = parts, state, callback
        self.update_metrics_every = update_metrics_every
        self.config = parts.config
        self.session: FeedbackSession | None = session_for(parts)
        self._device_states: torch.Tensor | None = None
        self._device_states_len = 0

    # ================================================================== the loop
    def run(self) -> LoopState:
        p, s, cfg = self.parts, self.state, self.config
        pebble = cfg.pebble
        obs: np.ndarray | None = None
        frame: np.ndarray | None = None  # the frame of obs, for a pixel reward model
        episode_return = 0.0
        episode_success = 0.0
        clock = LoopClock(s.wall_time, s.cpu_time)
        while s.step < cfg.steps:
            # ---------------------------------------------------- episode boundary
            if obs is None:
                s.wall_time, s.cpu_time = clock.read()
                self._maybe_evaluate()
                if s.step - s.last_checkpoint_step >= cfg.checkpoint_every:
                    s.last_checkpoint_step = s.step
                    self.emit("checkpoint", s, {})
                obs, _ = p.env.reset(seed=derive_seed(cfg.seed, "train-episode", s.episode))
                frame = p.render_frame(p.env) if p.render_frame is not None else None
                episode_return, episode_success = 0.0, 0.0

            # ---------------------------------------------------- feedback (PEBBLE)
            reset_now = False
            if p.learns_reward:
                if s.step == pebble.first_session_step:
                    self._feedback_session(first=True)
                    p.agent.reset_critic()  # SPEC: new critic, target and optimiser; actor kept
                    # B-Pref ``update_after_reset`` (agent/sac.py): the actor and target schedules
                    # count this loop's index, so the target takes one Polyak step every
                    # ``critic_target_update_every`` reset updates (passing s.step to all of them
                    # moved it at every one); and they replace this step's regular update.
                    for index in range(pebble.reset_updates):
                        p.agent.update(self._sample_batch(), index, return_metrics=False)
                    reset_now = True
                elif self.session is not None and self.session.due(s, s.step):
                    self._feedback_session(first=False)

            # ---------------------------------------------------- act
            if s.step < pebble.num_seed_steps:
                action = p.rngs["actions"].uniform(-1.0, 1.0, size=p.env.action_space.shape).astype(np.float32)
            else:
                action = p.agent.act(obs, deterministic=False)

            # ---------------------------------------------------- update the agent
            if s.step >= pebble.num_seed_steps and not reset_now:
                # Metrics cost a host sync and a few ops (~3-8% of a small update): only when logged.
                logged = s.step % self.update_metrics_every == 0
                intrinsic = p.learns_reward and s.step < pebble.first_session_step
                batch = self._sample_batch(intrinsic=intrinsic)
                if p.bilevel is not None and p.bilevel.due(s.step, s.feedback_used):
                    # MRN: the reward's outer step, then SAC on the same batch, then a relabel.
                    meta_metrics, batch = p.bilevel.update(p.agent, batch)
                    metrics = p.agent.update(batch, s.step, return_metrics=True)
                    self._relabel({})
                    self.emit("update", s, {**metrics, **meta_metrics})
                else:
                    metrics = p.agent.update(batch, s.step, return_metrics=logged)
                    if logged:
                        self.emit("update", s, metrics)

            # ---------------------------------------------------- step the environment
            sim_state = p.capture_state(p.env) if p.capture_state is not None else None  # the state of obs
            next_obs, true_reward, terminated, truncated, info = p.env.step(action)
            bonus = 0.0
            next_frame = p.render_frame(p.env) if p.render_frame is not None else None
            if p.frozen_reward is not None:
                seen = frame if p.frozen_reward.observes_frames else obs
                reward = float(p.frozen_reward.predict(seen[None], action[None])[0])
            elif not p.learns_reward:
                reward = float(true_reward)
            elif p.reward_model is not None and s.sessions > 0:
                seen = frame if p.reward_model.observes_frames else obs
                assert seen is not None
                if p.bonus is not None:
                    rewards, bonuses = p.bonus.score(p.reward_model, seen[None], action[None])
                    reward, bonus = float(rewards[0]), float(bonuses[0])
                else:
                    reward = float(p.reward_model.predict(seen[None], action[None])[0])
            else:
                reward = 0.0  # overwritten by the relabel after the first session
            done = terminated or truncated
            p.buffer.add(obs, action, reward, float(true_reward), next_obs, terminated, done, frame, next_frame, bonus, sim_state)
            episode_return += float(true_reward)
            episode_success = max(episode_success, float(info.get("success", 0.0)))
            obs, frame = next_obs, next_frame
            s.step += 1
            self.emit("step", s, {})
            if done:
                s.episode += 1
                self.emit("episode", s, {"episode_return": episode_return, "episode_success": episode_success})
                obs = None

        s.wall_time, s.cpu_time = clock.read()
        self._maybe_evaluate(final=True)
        return s

    # ================================================================== pieces
    def _sample_batch(self, intrinsic: bool = False) -> TransitionBatch:
        p = self.parts
        index = p.buffer.sample_indices(self.config.sac.batch_size, p.rngs["replay"])
        data = p.buffer.gather(index)
        if p.bonus is not None and not intrinsic:
            assert p.buffer.bonuses is not None
            data["rewards"] = data["rewards"] + np.float32(p.bonus.weight(self.state.step)) * p.buffer.bonuses[index]
        batch = TransitionBatch.from_numpy(**data, device=p.device)
        if intrinsic:
            assert p.entropy is not None
            # B-Pref scores the batch's obs (which are buffer rows, so the zero self-distance is
            # skipped exactly); next_obs that end an episode are not in the buffer.
            rewards = p.entropy(batch.obs, self._buffered_states())
            batch = TransitionBatch(batch.obs, batch.actions, rewards, batch.next_obs, batch.not_terminated)
        return batch

    def _buffered_states(self) -> torch.Tensor:
        """All buffered observations as a tensor on the device (a view on CPU, an
        incrementally grown mirror on CUDA) -- the k-NN reference set of PEBBLE's entropy."""
        buffer = self.parts.buffer
        size = len(buffer)
        if self.parts.device.type == "cpu":
            return torch.from_numpy(buffer.obs[:size])
        if self._device_states is None or self._device_states.shape[0] < size:
            grown = torch.empty((max(size, self.config.pebble.first_session_step), buffer.obs_dim), device=self.parts.device)
            if self._device_states is not None:
                grown[: self._device_states_len] = self._device_states[: self._device_states_len]
            self._device_states = grown
        if self._device_states_len < size:
            new = torch.from_numpy(buffer.obs[self._device_states_len : size])
            self._device_states[self._device_states_len : size] = new.to(self.parts.device)
            self._device_states_len = size
        return self._device_states[:size]

    def _feedback_session(self, first: bool) -> None:
        """The shared feedback session (:class:`FeedbackSession`), then the relabel of the
        whole buffer with the new reward (and RUNE's bonus)."""
        p, s = self.parts, self.state
        assert self.session is not None
        started = time.perf_counter()
        metrics = self.session.run(s, p.buffer, first)
        relabelling = time.perf_counter()
        self._relabel(metrics)
        s.sessions += 1
        done = time.perf_counter()
        metrics["time/relabel_s"] = done - relabelling
        metrics["time/session_s"] = done - started
        self.emit("session", s, metrics)

    def _relabel(self, metrics: dict[str, float]) -> None:
        """Relabel the whole buffer with the current reward (a hook's, else the ensemble mean;
        with RUNE's bonus too, whose metrics go into ``metrics``)."""
        p, s, pebble = self.parts, self.state, self.config.pebble
        assert self.session is not None and p.reward_model is not None
        frames = p.reward_model.observes_frames  # relabel on frames, not states
        relabel = self.session.relabel_fn(s, p.buffer)
        if p.bonus is not None:
            bonus, model = p.bonus, p.reward_model
            if relabel is not None:
                raise RuntimeError("a hook's relabel_fn and a reward bonus cannot both relabel the buffer")
            p.buffer.relabel_with_bonus(lambda o, a: bonus.score(model, o, a), chunk_size=pebble.relabel_chunk, frames=frames)
            assert p.buffer.bonuses is not None
            metrics["rune/beta"] = bonus.weight(s.step)
            metrics["rune/bonus_mean"] = float(p.buffer.bonuses[: len(p.buffer)].mean())
        else:
            p.buffer.relabel(relabel or p.reward_model.predict, chunk_size=pebble.relabel_chunk, frames=frames)

    def _maybe_evaluate(self, final: bool = False) -> None:
        maybe_evaluate(self.state, self.config, self.evaluate, self.emit, final)

    def evaluate(self) -> tuple[np.ndarray, np.ndarray]:
        """``eval_episodes`` deterministic episodes: ground-truth returns and success flags."""
        agent = self.parts.agent
        return evaluate_policy(self.parts.eval_env, lambda obs: agent.act(obs, deterministic=True), self.config,
                               self.state.evaluations)
