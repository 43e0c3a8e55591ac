"""The preference-learning part of a loop: one component that PEBBLE and PrefPPO both call.

A loop that learns its reward from preferences (``algo=pebble|prefppo``) receives one
:class:`PreferenceLearner`; a loop on the ground truth (``sac``, ``ppo``) receives None. The
learner owns everything the reward is learned with -- the reward ensemble and its trainer, the
teacher, the query sampler, the durable preference log, the hooks (REED, the reward probe, the
query recorder), RUNE's bonus, the state-entropy reward of the unsupervised phase before the
first session, and the :class:`~reedrl.algorithms.session.FeedbackSession` -- and offers what a
loop asks of them:

- :meth:`~PreferenceLearner.session_due`: whether a session is due (the first one included);
- :meth:`~PreferenceLearner.run_session`: run it;
- :meth:`~PreferenceLearner.score`: r_hat and RUNE's bonus of a batch of (s, a);
  :meth:`~PreferenceLearner.with_bonus` and :meth:`~PreferenceLearner.training_reward`: what an
  agent trains on, ``r_hat + beta_t * bonus``;
- :meth:`~PreferenceLearner.relabel`: rewrite a replay buffer's rewards with the new r_hat;
- :meth:`~PreferenceLearner.state_dict` / :meth:`~PreferenceLearner.load_state_dict`: its part
  of a checkpoint, under the keys checkpoints have always had.

How the parts were configured is ``reedrl.runs.train``'s business (it builds the learner,
the human teacher included); the learner knows its parts only through their interfaces.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from reedrl.agents import StateEntropyReward
from reedrl.algorithms.hooks import LoopHook, RewardBonus, RewardTrainer
from reedrl.algorithms.loop import LoopState
from reedrl.algorithms.session import FeedbackSchedule, FeedbackSession
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.replay import ReplayBuffer
from reedrl.queries.base import QuerySampler
from reedrl.rewards import RewardEnsemble
from reedrl.teachers.base import Teacher


class PreferenceLearner:
    """The reward a loop learns from preferences, and the sessions that teach it.

    ``session``: the :class:`~reedrl.algorithms.session.FeedbackSession` over the reward model,
    its trainer, the teacher, the sampler, the preference log, the hooks and the loop's named
    generators (it draws from ``segments``, ``sampler``, ``hooks`` and ``unlabelled``); the
    learner exposes those parts as attributes of its own. ``entropy``: the state-entropy
    reward an agent trains on until the first session (PEBBLE's unsupervised phase; PrefPPO's
    the same). ``bonus``: an exploration bonus on r_hat
    (:class:`~reedrl.algorithms.hooks.RewardBonus`: RUNE's ensemble std, or a plugin's), or None. ``relabel_chunk``:
    transitions per forward when a buffer is relabelled.
    """

    def __init__(
        self, session: FeedbackSession, entropy: StateEntropyReward, bonus: RewardBonus | None = None,
        relabel_chunk: int = 65_536,
    ) -> None:
        self.session, self.entropy, self.bonus, self.relabel_chunk = session, entropy, bonus, relabel_chunk
        # The session's parts, as plain attributes (the loops read some at every step).
        self.schedule: FeedbackSchedule = session.schedule
        self.reward_model: RewardEnsemble = session.reward_model
        self.reward_trainer: RewardTrainer = session.reward_trainer
        self.teacher: Teacher = session.teacher
        self.sampler: QuerySampler = session.sampler
        self.preferences: PreferenceDataset = session.preferences
        self.hooks: list[LoopHook] = session.hooks
        self.observes_frames = self.reward_model.observes_frames
        """Whether r_hat is scored on uint8 frames rather than states (``reward.obs=pixels``)."""

    # ------------------------------------------------------------------ sessions
    def session_due(self, state: LoopState, last_session_step: int | None = None) -> bool:
        """Whether a session is due at ``state.step``: the first once ``first_session_step`` is
        reached, session i at ``first_session_step + i * session_every``, while feedback remains.
        With ``last_session_step`` (B-Pref's PrefPPO timing, ``prefppo.sessions_at_episode_ends``)
        a later session is due once ``session_every`` steps have passed since that step.

        A loop asks at every point it can hold a session, PEBBLE at every step, PrefPPO at every
        rollout boundary; its ``session_every`` is a whole number of those (PrefPPO's K is
        rounded up to whole rollouts), so each session falls on one."""
        schedule = self.schedule
        if state.feedback_used >= schedule.feedback:
            return False
        if last_session_step is not None and state.sessions > 0:
            return state.step - last_session_step >= schedule.session_every
        return state.step >= schedule.first_session_step + state.sessions * schedule.session_every

    def run_session(self, state: LoopState, buffer: ReplayBuffer) -> dict[str, float]:
        """One feedback session on ``buffer`` (:meth:`FeedbackSession.run`; the first, with
        uniform queries, while ``state.sessions`` is 0). The loop counts it in
        ``state.sessions`` once it has used the new reward. Returns the session's metrics."""
        return self.session.run(state, buffer, first=state.sessions == 0)

    # ------------------------------------------------------------------ the learned reward
    def score(self, obs: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``(r_hat (N,), bonus (N,) or None)`` float32 of ``obs`` ``(N, obs_dim)`` (or uint8
        frames ``(N, C, H, W)``, see :attr:`observes_frames`) and ``actions`` ``(N, act_dim)``:
        the ensemble mean and, with RUNE, the members' std (one forward for both)."""
        if self.bonus is None:
            return self.reward_model.predict(obs, actions), None
        return self.bonus.score(self.reward_model, obs, actions)

    def with_bonus(self, rewards: np.ndarray, bonuses: np.ndarray, step: int) -> np.ndarray:
        """``rewards + beta_t * bonuses`` at environment step ``step`` (RUNE's weight decays
        with the step, so PEBBLE applies it when a batch is drawn). Needs a bonus."""
        assert self.bonus is not None
        return rewards + np.float32(self.bonus.weight(step)) * bonuses

    def training_reward(self, obs: np.ndarray, actions: np.ndarray, step: int) -> np.ndarray:
        """What an agent trains on at ``step``: r_hat, plus RUNE's weighted bonus; ``(N,)`` float32."""
        rewards, bonuses = self.score(obs, actions)
        if bonuses is not None:
            rewards = self.with_bonus(rewards, bonuses, step)
        return np.asarray(rewards, np.float32)

    def relabel(self, state: LoopState, buffer: ReplayBuffer) -> dict[str, float]:
        """Rewrite the rewards of every transition in ``buffer`` with the current reward: a
        hook's (:meth:`FeedbackSession.relabel_fn`), else r_hat; with RUNE, r_hat and the bonus
        both. Returns the bonus's metrics, ``PREFIX/beta`` and ``PREFIX/bonus_mean`` with the
        bonus's ``metric_prefix`` (RUNE's ``rune``; ``bonus`` when it has none); none without one."""
        relabel = self.session.relabel_fn(state, buffer)
        if self.bonus is None:
            buffer.relabel(relabel or self.reward_model.predict, chunk_size=self.relabel_chunk, frames=self.observes_frames)
            return {}
        if relabel is not None:
            raise RuntimeError("a hook's relabel_fn and a reward bonus cannot both relabel the buffer")
        scores = functools.partial(self.bonus.score, self.reward_model)
        buffer.relabel_with_bonus(scores, chunk_size=self.relabel_chunk, frames=self.observes_frames)
        assert buffer.bonuses is not None
        prefix = getattr(self.bonus, "metric_prefix", "bonus")
        return {f"{prefix}/beta": self.bonus.weight(state.step), f"{prefix}/bonus_mean": float(buffer.bonuses[: len(buffer)].mean())}

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """The learner's part of a checkpoint: the hooks' states, the preference log's query
        count (what a resume must find in the log, ``check_preference_log``), the entropy
        reward's running statistics, the reward model, its trainer and the teacher."""
        return {
            "hooks": [hook.state_dict() for hook in self.hooks],
            "preference_queries": self.preferences.num_queries,
            "entropy": self.entropy.state_dict(),
            "reward_model": self.reward_model.state_dict(),
            "reward_trainer": self.reward_trainer.state_dict(),
            "teacher": self.teacher.state_dict(),
        }

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` wrote (``saved`` is the whole checkpoint; the log
        itself is reopened by the builder)."""
        for hook, hook_state in zip(self.hooks, saved["hooks"], strict=True):
            hook.load_state_dict(hook_state)
        self.entropy.load_state_dict(saved["entropy"])
        self.reward_model.load_state_dict(saved["reward_model"])
        self.reward_trainer.load_state_dict(saved["reward_trainer"])
        self.teacher.load_state_dict(saved["teacher"])

    def close(self) -> None:
        """Release what the parts hold open: the human teacher's labelling server, the query
        recorder's store."""
        for part in (self.teacher, *self.hooks):
            if (close := getattr(part, "close", None)) is not None:
                close()
