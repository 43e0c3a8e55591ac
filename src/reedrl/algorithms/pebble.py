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

The loop composes its parts (:class:`PebbleComponents`) and reads what it needs of the run in
a :class:`PebbleSchedule`, never the run config. Everything preference learning adds (the reward
model, teacher, sessions, RUNE's bonus, the entropy reward of step 2) is one component, the
:class:`~reedrl.algorithms.preference.PreferenceLearner` PrefPPO uses too (None for ``sac``).

A pixel reward model (``reward.obs=pixels``) sees a frame of every buffered observation:
the loop renders one after each reset and each step (the policy still acts on state), and the
buffer keeps each once (:class:`reedrl.data.frames.FrameStore`).

Checkpoints are taken at episode boundaries only, so a resumed run restarts from a fresh
``reset`` whose seed depends on the episode index: the continuation is exactly the run that
was interrupted. Labels given after the last checkpoint are in the durable preference log and
are reused, never asked again.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch

from reedrl.agents import SACAgent
from reedrl.algorithms.evaluation import evaluate_policy, maybe_evaluate
from reedrl.algorithms.loop import Callback, LoopSchedule, LoopState
from reedrl.algorithms.mrn import BilevelUpdate
from reedrl.algorithms.preference import PreferenceLearner
from reedrl.data.replay import ReplayBuffer
from reedrl.data.transitions import TransitionBatch
from reedrl.rewards import RewardEnsemble
from reedrl.utils.clock import LoopClock
from reedrl.utils.rng import derive_seed


@dataclass(frozen=True)
class PebbleSchedule(LoopSchedule):
    """What the PEBBLE/SAC loop reads of the run besides its components (the sessions' own
    schedule is the preference learner's)."""

    num_seed_steps: int
    """Uniform-random actions at the start (``pebble.num_seed_steps``, for ``algo=sac`` too)."""
    reset_updates: int
    """SAC updates right after the critic reset at the first session (``pebble.reset_updates``)."""
    batch_size: int
    """Transitions per SAC update (``sac.batch_size``)."""


@dataclass
class PebbleComponents:
    """Everything the PEBBLE/SAC loop composes. ``learner`` is None for ``algo=sac``."""

    schedule: PebbleSchedule
    env: gym.Env
    eval_env: gym.Env
    agent: SACAgent
    buffer: ReplayBuffer
    device: torch.device
    rngs: dict[str, np.random.Generator]
    """The run's named generators; the loop draws ``actions`` and ``replay``."""
    learner: PreferenceLearner | None = None
    """The learned reward and its feedback sessions (``algo=pebble``)."""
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


class PebbleLoop:
    """Runs the loop over :class:`PebbleComponents`; the state is in :attr:`state`."""

    def __init__(
        self, parts: PebbleComponents, state: LoopState, callback: Callback, update_metrics_every: int = 1000
    ) -> None:
        self.parts, self.state, self.emit = parts, state, callback
        self.update_metrics_every = update_metrics_every
        self.schedule = parts.schedule
        self._device_states: torch.Tensor | None = None
        self._device_states_len = 0

    # ================================================================== the loop
    def run(self) -> LoopState:
        p, s, schedule, learner = self.parts, self.state, self.schedule, self.parts.learner
        obs: np.ndarray | None = None
        frame: np.ndarray | None = None  # the frame of obs, for a pixel reward model
        episode_return = 0.0
        episode_success = 0.0
        clock = LoopClock(s.wall_time, s.cpu_time)
        while s.step < schedule.steps:
            # ---------------------------------------------------- episode boundary
            if obs is None:
                s.wall_time, s.cpu_time = clock.read()
                self._maybe_evaluate()
                if s.step - s.last_checkpoint_step >= schedule.checkpoint_every:
                    s.last_checkpoint_step = s.step
                    self.emit("checkpoint", s, {})
                obs, _ = p.env.reset(seed=derive_seed(schedule.seed, "train-episode", s.episode))
                frame = p.render_frame(p.env) if p.render_frame is not None else None
                episode_return, episode_success = 0.0, 0.0

            # ---------------------------------------------------- feedback (PEBBLE)
            reset_now = False
            if learner is not None and learner.session_due(s):
                first = s.sessions == 0
                self._feedback_session()
                if first:
                    p.agent.reset_critic()  # SPEC: new critic, target and optimiser; actor kept
                    # B-Pref ``update_after_reset`` (agent/sac.py): the actor and target schedules
                    # count this loop's index, so the target takes one Polyak step every
                    # ``critic_target_update_every`` reset updates (passing s.step to all of them
                    # moved it at every one); and they replace this step's regular update.
                    for index in range(schedule.reset_updates):
                        p.agent.update(self._sample_batch(), index, return_metrics=False)
                    reset_now = True

            # ---------------------------------------------------- act
            if s.step < schedule.num_seed_steps:
                action = p.rngs["actions"].uniform(-1.0, 1.0, size=p.env.action_space.shape).astype(np.float32)
            else:
                action = p.agent.act(obs, deterministic=False)

            # ---------------------------------------------------- update the agent
            if s.step >= schedule.num_seed_steps and not reset_now:
                # Metrics cost a host sync and a few ops (~3-8% of a small update): only when logged.
                logged = s.step % self.update_metrics_every == 0
                # The unsupervised phase: the state-entropy reward until the first session.
                intrinsic = learner is not None and s.sessions == 0
                batch = self._sample_batch(intrinsic=intrinsic)
                if p.bilevel is not None and p.bilevel.due(s.step, s.feedback_used):
                    # MRN: the reward's outer step, then SAC on the same batch, then a relabel.
                    assert learner is not None
                    meta_metrics, batch = p.bilevel.update(p.agent, batch)
                    metrics = p.agent.update(batch, s.step, return_metrics=True)
                    learner.relabel(s, p.buffer)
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
            elif learner is None:
                reward = float(true_reward)
            elif s.sessions > 0:
                seen = frame if learner.observes_frames else obs
                assert seen is not None
                rewards, bonuses = learner.score(seen[None], action[None])
                reward = float(rewards[0])
                if bonuses is not None:
                    bonus = float(bonuses[0])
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
        p, learner = self.parts, self.parts.learner
        index = p.buffer.sample_indices(self.schedule.batch_size, p.rngs["replay"])
        data = p.buffer.gather(index)
        if learner is not None and learner.bonus is not None and not intrinsic:
            assert p.buffer.bonuses is not None
            data["rewards"] = learner.with_bonus(data["rewards"], p.buffer.bonuses[index], self.state.step)
        batch = TransitionBatch.from_numpy(**data, device=p.device)
        if intrinsic:
            assert learner is not None
            # B-Pref scores the batch's obs (which are buffer rows, so the zero self-distance is
            # skipped exactly); next_obs that end an episode are not in the buffer.
            rewards = learner.entropy(batch.obs, self._buffered_states())
            batch = TransitionBatch(batch.obs, batch.actions, rewards, batch.next_obs, batch.not_terminated)
        return batch

    def _buffered_states(self) -> torch.Tensor:
        """All buffered observations as a tensor on the device (a view on CPU, an
        incrementally grown mirror on CUDA) -- the k-NN reference set of PEBBLE's entropy."""
        buffer, learner = self.parts.buffer, self.parts.learner
        size = len(buffer)
        if self.parts.device.type == "cpu":
            return torch.from_numpy(buffer.obs[:size])
        if self._device_states is None or self._device_states.shape[0] < size:
            assert learner is not None
            # First sized for the whole unsupervised phase: it grows no more until it ends.
            grown = torch.empty((max(size, learner.schedule.first_session_step), buffer.obs_dim), device=self.parts.device)
            if self._device_states is not None:
                grown[: self._device_states_len] = self._device_states[: self._device_states_len]
            self._device_states = grown
        if self._device_states_len < size:
            new = torch.from_numpy(buffer.obs[self._device_states_len : size])
            self._device_states[self._device_states_len : size] = new.to(self.parts.device)
            self._device_states_len = size
        return self._device_states[:size]

    def _feedback_session(self) -> None:
        """A feedback session (:meth:`PreferenceLearner.run_session`), then the relabel of the
        whole buffer with the new reward (and RUNE's bonus)."""
        p, s = self.parts, self.state
        assert p.learner is not None
        started = time.perf_counter()
        metrics = p.learner.run_session(s, p.buffer)
        relabelling = time.perf_counter()
        metrics.update(p.learner.relabel(s, p.buffer))
        s.sessions += 1
        done = time.perf_counter()
        metrics["time/relabel_s"] = done - relabelling
        metrics["time/session_s"] = done - started
        self.emit("session", s, metrics)

    def _maybe_evaluate(self, final: bool = False) -> None:
        maybe_evaluate(self.state, self.schedule, self.evaluate, self.emit, final)

    def evaluate(self) -> tuple[np.ndarray, np.ndarray]:
        """``eval_episodes`` deterministic episodes: ground-truth returns and success flags."""
        agent = self.parts.agent
        return evaluate_policy(self.parts.eval_env, lambda obs: agent.act(obs, deterministic=True), self.schedule,
                               self.state.evaluations)
