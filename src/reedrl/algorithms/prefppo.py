"""The PPO loop: PrefPPO (B-Pref ``train_PrefPPO.py``; BASELINES.md section 3) and PPO on
the ground truth.

``algo=ppo`` collects rollouts of ``ppo.n_steps`` steps from ``prefppo.num_envs`` envs and
trains on the environment's reward. ``algo=prefppo``:

1. for ``prefppo.unsup_steps`` environment steps (summed over envs) the reward of (s_t, a_t) is
   PEBBLE's k-NN state entropy of the raw s_t among every raw state of the phase so far (s_t
   included, its zero self-distance skipped; k = 5, running std), and each update runs
   ``ppo.unsuper_n_epochs`` (50) epochs instead of ``ppo.n_epochs`` (20);
2. after the update of the rollout that reaches it: the first feedback session (uniform
   sampler) and the value head reset -- only the final value layer, as B-Pref's
   ``policy.reset_value()``: the trunk's features of the states stay useful, the head's scale
   was fitted to the entropy reward;
3. from then on each step's reward is r_hat(s_t, a_t) when it is collected (B-Pref; with
   ``bonus=rune``, + beta * the ensemble's std, beta constant 0.01); a session runs after a
   rollout is collected, before its GAE, every K steps (rounded up to whole rollouts) while
   feedback remains, and ``prefppo.relabel_rollout`` rescores that rollout with the new r_hat.

Sessions, r_hat and RUNE's bonus are those of
:class:`reedrl.algorithms.preference.PreferenceLearner`, the component PEBBLE calls (None for
``ppo``): REED, RUNE and the reward probe plug in there. The loop reads what it needs of the run
in a :class:`PPOSchedule`, never the run config. Their segments, reference returns and REED's
(s_t, a_t, s_{t+k}) come from a transition store (a :class:`ReplayBuffer` of ``capacity``
rows, every step of every env, the unsupervised phase included), fed whole episodes by
:class:`reedrl.data.episode_staging.EpisodeStaging`.

Episodes are reset by the loop (gymnasium's autoreset disabled), each with a seed derived from
(run seed, env, episode of that env). Checkpoints are taken at rollout boundaries where every
env has just been reset (DMC: every second rollout), so a resumed run re-resets them with the
same seeds and continues exactly as the uninterrupted run.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch

from reedrl.agents import PPOAgent
from reedrl.agents.ppo import PPORollout
from reedrl.algorithms.evaluation import evaluate_policy, maybe_evaluate
from reedrl.algorithms.loop import Callback, LoopSchedule, LoopState
from reedrl.algorithms.preference import PreferenceLearner
from reedrl.data.episode_staging import EpisodeStaging
from reedrl.data.replay import ReplayBuffer
from reedrl.utils.clock import LoopClock
from reedrl.utils.rng import derive_seed
from reedrl.utils.running_stats import RunningMeanStd
from reedrl.utils.threads import torch_threads


@dataclass(frozen=True)
class PPOSchedule(LoopSchedule):
    """What the PPO loop reads of the run besides its components (the sessions' own schedule is
    the preference learner's; the clip schedule is the agent's, ``PPOConfig.clip_at``)."""

    num_envs: int
    """Environments stepped together (``prefppo.num_envs``)."""
    rollout_steps: int
    """Steps per env of a rollout (``ppo.n_steps``)."""
    epochs: int
    """Passes over a rollout per update (``ppo.n_epochs``)."""
    unsupervised_epochs: int
    """Passes per update in the unsupervised phase (``ppo.unsuper_n_epochs``)."""
    relabel_rollout: bool
    """Rescore a rollout with the newest r_hat when a session ran after it was collected
    (``prefppo.relabel_rollout``)."""
    reward_normalized_obs: bool = False
    """The reward model and the stored segments see the policy's normalised observations
    (``prefppo.reward_normalized_obs``, B-Pref's), not raw ones."""
    sessions_at_episode_ends: bool = False
    """B-Pref's timing (``prefppo.sessions_at_episode_ends``): a session after the first only
    after a rollout in which some env ended an episode, K after the previous session."""


@dataclass
class PrefPPOState(LoopState):
    """Counters of the PPO loop: :class:`LoopState`'s and the PPO loop's own; saved in every
    checkpoint."""

    env_episodes: list[int] = field(default_factory=list)
    """Episodes started per env (the reset seed of the next one derives from it)."""
    updates: int = 0
    last_session_step: int = 0
    """Step of the last session (a record: when the next is due is the learner's schedule)."""


class ObservationNormalizer:
    """Running mean/std of the policy's observations, clipped (B-Pref ``VecNormalize`` with
    ``norm_reward=False``); updated with every collected batch, frozen for evaluation."""

    def __init__(self, obs_dim: int, clip: float, enabled: bool) -> None:
        self.stats, self.clip, self.enabled = RunningMeanStd((obs_dim,)), clip, enabled

    def update(self, obs: np.ndarray) -> None:
        if self.enabled:
            self.stats.update(torch.from_numpy(obs))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if not self.enabled:
            return obs
        mean = self.stats.mean.numpy()
        var = self.stats.m2.numpy() / max(self.stats.count, 1)
        return np.clip((obs - mean) / np.sqrt(var + 1e-8), -self.clip, self.clip).astype(np.float32)

    def state_dict(self) -> dict[str, object]:
        return {"stats": self.stats.state_dict()}

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.stats.load_state_dict(state["stats"])  # type: ignore[arg-type]


class PhaseStates:
    """The raw states of PrefPPO's unsupervised phase (the k-NN reference set), grown by
    doubling; checkpointed with the loop."""

    def __init__(self, obs_dim: int) -> None:
        self.rows, self.size = np.zeros((1024, obs_dim), np.float32), 0

    def add(self, obs: np.ndarray) -> None:
        if self.rows.shape[0] < self.size + len(obs):
            grown = np.zeros((max(self.size + len(obs), 2 * self.rows.shape[0]), self.rows.shape[1]), np.float32)
            grown[: self.size] = self.rows[: self.size]
            self.rows = grown
        self.rows[self.size : self.size + len(obs)] = obs
        self.size += len(obs)

    def view(self) -> np.ndarray:
        return self.rows[: self.size]

    def state_dict(self) -> dict[str, object]:
        return {"states": self.view().copy()}

    def load_state_dict(self, state: dict[str, object]) -> None:
        states = np.asarray(state["states"], np.float32)
        self.rows, self.size = np.zeros((max(1024, len(states)), self.rows.shape[1]), np.float32), 0
        self.add(states)


@dataclass
class PrefPPOComponents:
    """Everything the PPO loop composes. ``learner`` is None for ``algo=ppo``."""

    schedule: PPOSchedule
    envs: gym.vector.VectorEnv
    eval_env: gym.Env
    agent: PPOAgent
    buffer: ReplayBuffer
    """The transition store (every step of every env, whole episodes)."""
    device: torch.device
    rngs: dict[str, np.random.Generator]
    obs_normalizer: ObservationNormalizer
    learner: PreferenceLearner | None = None
    """The learned reward and its feedback sessions (``algo=prefppo``)."""
    phase_states: PhaseStates | None = None
    """Raw states of the unsupervised phase so far (the k-NN reference set); None after it."""
    capture_states: Callable[[gym.vector.VectorEnv], np.ndarray] | None = None
    """Reads each env's simulator state ``(num_envs, P)``, stored with each transition, when
    queries are shown to a person as clips (``pebble.teacher=human``); None otherwise."""


class PrefPPOLoop:
    """Runs the PPO loop over :class:`PrefPPOComponents`; the state is in :attr:`state`."""

    def __init__(self, parts: PrefPPOComponents, state: PrefPPOState, callback: Callback) -> None:
        self.parts, self.state, self.emit, self.schedule = parts, state, callback, parts.schedule
        n = self.schedule.num_envs
        if not state.env_episodes:
            state.env_episodes = [0] * n
        self.staging = EpisodeStaging(parts.buffer, n)
        self._returns = np.zeros(n)
        self._successes = np.zeros(n)

    # ================================================================== the loop
    def run(self) -> PrefPPOState:
        p, s, schedule, learner = self.parts, self.state, self.schedule, self.parts.learner
        n, horizon = schedule.num_envs, schedule.rollout_steps
        clock = LoopClock(s.wall_time, s.cpu_time)
        # Every env at an episode start: a clean boundary (a resumed run restarts the episodes
        # its checkpoint was taken at the start of).
        obs = self._reset(np.ones(n, dtype=bool), restart=s.step > 0)
        clean = True
        while s.step < schedule.steps:
            s.wall_time, s.cpu_time = clock.read()
            self._maybe_evaluate()
            if clean and s.step - s.last_checkpoint_step >= schedule.checkpoint_every:
                s.last_checkpoint_step = s.step
                self.emit("checkpoint", s, {})
            unsupervised = learner is not None and s.sessions == 0
            rollout, obs, clean = self._collect(obs, horizon, unsupervised)
            if learner is not None and not unsupervised and self._session_due(rollout):
                self._feedback_session()
                if schedule.relabel_rollout:
                    seen = rollout["obs"] if schedule.reward_normalized_obs else rollout["raw_obs"]
                    rollout["rewards"] = self._score(seen, rollout["actions"])
            advantages, returns = p.agent.compute_gae(
                rollout["rewards"], rollout["values"], rollout["next_values"], rollout["terminated"], rollout["truncated"]
            )
            progress_remaining = max(0.0, 1.0 - s.step / schedule.steps)
            metrics = p.agent.update(
                PPORollout(rollout["obs"], rollout["raw_actions"], rollout["log_probs"], advantages, returns, rollout["values"]),
                epochs=schedule.unsupervised_epochs if unsupervised else schedule.epochs,
                clip=p.agent.config.clip_at(progress_remaining),
            )
            s.updates += 1
            self.emit("update", s, metrics)
            # The first session: after the update of the rollout that ends the unsupervised phase.
            if unsupervised and learner is not None and learner.session_due(s):
                self._feedback_session()
                p.agent.reset_value_head()  # B-Pref policy.reset_value(): the final value layer only
                p.phase_states = None  # the k-NN reference set is needed no more
        s.wall_time, s.cpu_time = clock.read()
        self._maybe_evaluate(final=True)
        return s

    # ================================================================== pieces
    def _reset(self, mask: np.ndarray, obs: np.ndarray | None = None, restart: bool = False) -> np.ndarray:
        """Start the next episode of the envs in ``mask``, each with its derived seed; returns
        every env's obs. ``restart``: start the current episodes again instead (a resume at a
        clean boundary, where every env had just been reset)."""
        s = self.state
        offset = 1 if restart else 0
        seeds = [derive_seed(self.schedule.seed, "train-episode", i, s.env_episodes[i] - offset) for i in range(len(mask))]
        fresh, _ = self.parts.envs.reset(seed=seeds, options={"reset_mask": mask})
        if not restart:
            for i in np.flatnonzero(mask):
                s.env_episodes[i] += 1
        if obs is None:
            return np.asarray(fresh, dtype=np.float32)
        obs = obs.copy()
        obs[mask] = fresh[mask]
        return obs

    def _collect(self, obs: np.ndarray, horizon: int, unsupervised: bool) -> tuple[dict[str, np.ndarray], np.ndarray, bool]:
        """One rollout of ``horizon`` steps per env. Returns its arrays, the obs after it and
        whether every env is at an episode start (a clean boundary)."""
        p = self.parts
        n, obs_dim = obs.shape
        act_dim = p.envs.single_action_space.shape[0]
        out = {
            "obs": np.zeros((horizon, n, obs_dim), np.float32),
            "raw_obs": np.zeros((horizon, n, obs_dim), np.float32),
            "raw_actions": np.zeros((horizon, n, act_dim), np.float32),
            "actions": np.zeros((horizon, n, act_dim), np.float32),
            "log_probs": np.zeros((horizon, n), np.float32),
            "values": np.zeros((horizon, n), np.float32),
            "rewards": np.zeros((horizon, n), np.float32),
            "next_values": np.zeros((horizon, n), np.float32),
            "terminated": np.zeros((horizon, n), bool),
            "truncated": np.zeros((horizon, n), bool),
        }
        # Acting is a (num_envs, obs_dim) forward per step: one thread does it as fast as two,
        # and idle torch threads would spin on the core the env workers need (``torch_threads``).
        # Not in the unsupervised phase, whose k-NN entropy reward is a large product per step.
        single = p.device.type == "cpu" and not unsupervised
        with torch_threads(1) if single else contextlib.nullcontext():
            obs, clean = self._collect_steps(out, obs, horizon, unsupervised)
        # rows not ended by a truncation bootstrap from the next row's value (the last row
        # from the value of the obs after the rollout; a terminated row's is ignored by GAE)
        following = np.concatenate([out["values"][1:], p.agent.value(p.obs_normalizer(obs))[None]], axis=0)
        keep = out["truncated"]
        out["next_values"] = np.where(keep, out["next_values"], following)
        return out, obs, clean

    def _collect_steps(self, out: dict[str, np.ndarray], obs: np.ndarray, horizon: int, unsupervised: bool) -> tuple[np.ndarray, bool]:
        """Fill ``out``'s rows by stepping the envs ``horizon`` times from ``obs``; returns the obs
        after the last step and whether every env is at an episode start."""
        p, s, learner = self.parts, self.state, self.parts.learner
        n = obs.shape[0]
        clean = False
        normalized = self.schedule.reward_normalized_obs
        for t in range(horizon):
            p.obs_normalizer.update(obs)
            policy_obs = p.obs_normalizer(obs)
            step = p.agent.act(policy_obs)
            sim_states = p.capture_states(p.envs) if p.capture_states is not None else None  # the states of obs
            next_obs, true_rewards, terminated, truncated, infos = p.envs.step(step.actions)
            next_obs = np.asarray(next_obs, dtype=np.float32)
            terminated, truncated = np.asarray(terminated, bool), np.asarray(truncated, bool)
            if unsupervised:
                rewards = self._entropy_reward(obs)
            elif learner is not None:
                rewards = self._score(policy_obs if normalized else obs, step.actions)
            else:
                rewards = np.asarray(true_rewards, np.float32)
            out["obs"][t], out["raw_obs"][t], out["raw_actions"][t], out["actions"][t] = policy_obs, obs, step.raw_actions, step.actions
            out["log_probs"][t], out["values"][t], out["rewards"][t] = step.log_probs, step.values, rewards
            out["terminated"][t], out["truncated"][t] = terminated, truncated
            done = terminated | truncated
            # The transition store (query segments, REED) keeps what the reward model sees.
            stored, stored_next = (policy_obs, p.obs_normalizer(next_obs)) if normalized else (obs, next_obs)
            self.staging.add(stored, step.actions, rewards, true_rewards, stored_next, terminated, done, sim_states=sim_states)
            # The value of each step's true next state: a truncation bootstraps from its final
            # observation (before the reset); the others are the next row's values (filled below).
            if truncated.any():
                out["next_values"][t][truncated] = p.agent.value(p.obs_normalizer(next_obs[truncated]))
            self._returns += np.asarray(true_rewards, np.float64)
            success = infos.get("success") if isinstance(infos, dict) else None
            if success is not None:
                self._successes = np.maximum(self._successes, np.asarray(success, np.float64))
            s.step += n
            for i in np.flatnonzero(done):
                s.episode += 1
                self.emit("episode", s, {"episode_return": float(self._returns[i]), "episode_success": float(self._successes[i])})
                self._returns[i], self._successes[i] = 0.0, 0.0
            self.emit("step", s, {})
            obs = self._reset(done, next_obs) if done.any() else next_obs
            clean = bool(done.all())
        return obs, clean

    def _entropy_reward(self, obs: np.ndarray) -> np.ndarray:
        """k-NN state entropy of each raw s_t among the phase's raw states, s_t added first."""
        p = self.parts
        assert p.learner is not None and p.phase_states is not None
        p.phase_states.add(obs)
        states = torch.from_numpy(p.phase_states.view())
        return p.learner.entropy(torch.from_numpy(obs), states).squeeze(1).numpy().astype(np.float32)

    def _score(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """r_hat (+ RUNE's weighted std) of raw (s, a) rows, any leading shape."""
        learner = self.parts.learner
        assert learner is not None
        flat_obs, flat_act = obs.reshape(-1, obs.shape[-1]), actions.reshape(-1, actions.shape[-1])
        return learner.training_reward(flat_obs, flat_act, self.state.step).reshape(obs.shape[:-1])

    def _session_due(self, rollout: dict[str, np.ndarray]) -> bool:
        """Whether a session (after the first) is due after ``rollout``: the learner's schedule,
        or with ``sessions_at_episode_ends`` B-Pref's rule (some env ended an episode in the
        rollout, K steps since the last session)."""
        learner, s = self.parts.learner, self.state
        assert learner is not None
        if not self.schedule.sessions_at_episode_ends:
            return learner.session_due(s)
        ended = bool((rollout["terminated"] | rollout["truncated"]).any())
        return ended and learner.session_due(s, last_session_step=s.last_session_step)

    def _feedback_session(self) -> None:
        s, learner = self.state, self.parts.learner
        assert learner is not None
        started = time.perf_counter()
        metrics = learner.run_session(s, self.parts.buffer)
        s.sessions += 1
        s.last_session_step = s.step
        metrics["time/session_s"] = time.perf_counter() - started
        self.emit("session", s, metrics)

    def _maybe_evaluate(self, final: bool = False) -> None:
        maybe_evaluate(self.state, self.schedule, self.evaluate, self.emit, final)

    def evaluate(self) -> tuple[np.ndarray, np.ndarray]:
        """``eval_episodes`` deterministic episodes (frozen observation statistics)."""
        p = self.parts

        def act(obs: np.ndarray) -> np.ndarray:
            return p.agent.act(p.obs_normalizer(np.asarray(obs, np.float32)[None]), deterministic=True).actions[0]

        return evaluate_policy(p.eval_env, act, self.schedule, self.state.evaluations)
