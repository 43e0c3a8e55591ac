"""One feedback session, the component every preference loop (PEBBLE, PrefPPO) calls.

A session (SPEC.md, "Query selection"; paper Alg. 1):

1. the hooks' ``before_reward_update`` (REED trains its SPR task here);
2. the teacher's adaptive thresholds follow the mean return of the last episodes;
3. ``num_queries`` pairs are selected from candidate segments of recent complete episodes
   (uniform at the first session, the configured sampler after);
4. they are labelled -- labels stored before a crash first, the teacher for the rest -- and
   appended to the durable preference log;
5. the reward model is trained on every labelled pair, then the hooks' ``after_reward_update``.

What the session stores and hands the trainer is the trainer's say (its ``window``, ``pool``
and ``unlabelled_per_query``, :class:`reedrl.algorithms.hooks.RewardTrainer`). With SURF
(``reward_trainer=surf``) the stored segments have ``l + 2w`` steps and the teacher labels their
centre ``l`` (:func:`reedrl.rewards.surf.label_stored_pairs`), and after the labelled pairs
``M * inv_label_ratio`` uniform pairs join the trainer's unlabelled pool, whose segments the
trainer receives (BASELINES.md section 1, "Session"). How the teacher is asked is the teacher's
say (its ``asks_person``, :class:`reedrl.teachers.base.Teacher`).

The loops reach the session through :class:`reedrl.algorithms.preference.PreferenceLearner`,
which also says when one is due and what a loop does with the new reward (PEBBLE relabels its
replay buffer, PrefPPO scores its next rollouts); :meth:`FeedbackSession.relabel_fn` gives the
reward function a hook asks for, if any. REED, RUNE, SURF and MRN plug in here and in the
loops' small hook points, never in a copy of this logic.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from reedrl.algorithms.hooks import LoopHook, RewardTrainer, SessionContext
from reedrl.algorithms.loop import LoopState
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.replay import ReplayBuffer, RewardFunction
from reedrl.data.segments import SegmentPairs, Segments
from reedrl.queries import make_sampler
from reedrl.queries.base import QuerySampler
from reedrl.rewards import RewardEnsemble
from reedrl.rewards.surf import label_stored_pairs
from reedrl.teachers.base import QueryContext, QueryTeacher, Teacher

UNINFORMATIVE_SHARE = 0.9
"""A session whose labels are at least this share "equal" or skipped teaches the reward little."""


def uninformative_labels(labels: np.ndarray, session: int) -> str | None:
    """A one-line warning when ``labels`` (one session's) are all or almost all "equal" (0.5) or
    skipped (nan): the Bradley-Terry loss then stays near ln 2 and the reward learns nothing."""
    count = len(labels)
    equal, skipped = int(np.sum(labels == 0.5)), int(np.isnan(labels).sum())
    if count == 0 or equal + skipped < UNINFORMATIVE_SHARE * count:
        return None
    return (
        f"session {session}: {equal + skipped} of {count} labels are 'equal' ({equal}) or skipped ({skipped}), so the "
        f"reward learns almost nothing from them; likely cause: the true return is (nearly) constant over the "
        f"segments (a reward that stays 0 until the task is solved, as hopper-stand's early on), or a teacher's "
        f"equal/skip threshold above the segments' return differences"
    )


@dataclass(frozen=True)
class FeedbackSchedule:
    """When feedback sessions run and what each asks (``pebble.*``, resolved for the loop by
    ``reedrl.runs.train``)."""

    feedback: int
    """Total query budget (skipped queries count against it)."""
    queries_per_session: int
    """M, queries per session (the last one may ask fewer: what is left of the budget)."""
    first_session_step: int
    """Step of the first session: PEBBLE's ``num_seed_steps + num_unsup_steps``; PrefPPO's the
    end of the first rollout that reaches ``prefppo.unsup_steps``."""
    session_every: int
    """Steps between sessions: PEBBLE's K; PrefPPO's K rounded up to whole rollouts (the
    boundaries it can hold a session at)."""
    segment_length: int
    """l, the steps of a query segment the teacher judges."""
    recent_episodes: int
    """Segments are drawn from this many most recent complete episodes."""
    reference_episodes: int
    """The teacher's adaptive thresholds follow the mean return of this many last episodes."""
    reward_batch_size: int | None
    """Pairs per reward-trainer step (``reward.batch_size``); None: M."""


class FeedbackSession:
    """Selects, labels and learns from one session's queries; see the module docstring.

    ``schedule``: what each session asks (budget, M, segment length, recent episodes);
    ``rngs``: the loop's named generators (``segments``, ``sampler``, ``hooks``, and
    ``unlabelled`` with a pool), so a session draws exactly what it drew when it was a method of
    the PEBBLE loop. The trainer's ``window`` (steps stored on each side of the labelled ``l``)
    sets the stored segments' length; its ``pool``, when it has one, gets ``unlabelled_per_query``
    uniform pairs per query of every session, and the trainer its segments as ``unlabelled=``.
    """

    def __init__(
        self,
        schedule: FeedbackSchedule,
        reward_model: RewardEnsemble,
        reward_trainer: RewardTrainer,
        teacher: Teacher,
        sampler: QuerySampler,
        preferences: PreferenceDataset,
        hooks: Sequence[LoopHook],
        rngs: dict[str, np.random.Generator],
    ) -> None:
        self.schedule, self.reward_model, self.reward_trainer = schedule, reward_model, reward_trainer
        self.teacher, self.sampler, self.preferences = teacher, sampler, preferences
        self.hooks, self.rngs = list(hooks), rngs
        self.window = reward_trainer.window
        self.unlabelled, self.unlabelled_per_query = reward_trainer.pool, reward_trainer.unlabelled_per_query
        self.stored_length = schedule.segment_length + 2 * self.window
        self._uniform = make_sampler("uniform")

    def context(self, state: LoopState, buffer: ReplayBuffer) -> SessionContext:
        return SessionContext(state.step, state.sessions, buffer, self.reward_model, self.preferences, self.rngs["hooks"])

    def run(self, state: LoopState, buffer: ReplayBuffer, first: bool) -> dict[str, float]:
        """Steps 1-5 of the module docstring on ``buffer`` (segments, reference returns, the
        hooks' data); advances ``state``'s feedback counters (not ``sessions``: the loop counts a
        session once it has used the new reward). Returns the metrics, timings included."""
        schedule = self.schedule
        metrics: dict[str, float] = {}
        started = time.perf_counter()
        for hook in self.hooks:
            metrics.update(hook.before_reward_update(self.context(state, buffer)))
        selecting = time.perf_counter()

        returns = buffer.recent_episode_returns(schedule.reference_episodes)
        if len(returns):
            self.teacher.update_reference(mean_episode_return=float(returns.mean()))

        num_queries = min(schedule.queries_per_session, schedule.feedback - state.feedback_used)
        sampler = self._uniform if first else self.sampler
        candidates = self._draw_candidates(buffer, num_queries * sampler.candidate_multiplier)
        index = sampler.select(
            candidates, num_queries, self.rngs["sampler"], self.reward_model.preference_probabilities, self._labelled_pairs()
        )
        labels = self._label(state, candidates.subset(index), buffer)
        training = time.perf_counter()

        state.feedback_used += num_queries
        state.feedback_labelled += int(np.count_nonzero(~np.isnan(labels)))
        extra = {}
        if self.unlabelled is not None:
            # SURF: after the labelled pairs, whatever the sampler; the last session's cut M cuts them too.
            self.unlabelled.draw(buffer, num_queries * self.unlabelled_per_query, self.rngs["unlabelled"])
            extra["unlabelled"] = self.unlabelled.segments(buffer, frames=self.reward_model.observes_frames)
        if self.preferences.num_labelled > 0:
            arrays = self.preferences.training_arrays(frames=self.reward_model.observes_frames)
            metrics.update(self.reward_trainer.train(*arrays, batch_size=schedule.reward_batch_size or num_queries, **extra))
            state.reward_accuracy = float(metrics.get("reward/accuracy", math.nan))
        for hook in self.hooks:
            metrics.update(hook.after_reward_update(self.context(state, buffer)))
        done = time.perf_counter()
        metrics.update(
            {
                # where a session's time goes (hooks = REED's SPR epochs; labelling includes the teacher)
                "time/hooks_before_s": selecting - started,
                "time/select_and_label_s": training - selecting,
                "time/reward_train_s": done - training,
                "feedback/used": state.feedback_used,
                "feedback/labelled": state.feedback_labelled,
                "feedback/session_skipped": float(np.isnan(labels).sum()),
            }
        )
        return metrics

    def relabel_fn(self, state: LoopState, buffer: ReplayBuffer) -> RewardFunction | None:
        """The reward function the first hook that has one asks stored data to be relabelled
        with (None: the reward ensemble's mean)."""
        context = self.context(state, buffer)
        return next((fn for hook in self.hooks if (fn := hook.relabel_fn(context)) is not None), None)

    # ------------------------------------------------------------------ pieces
    def _draw_candidates(self, buffer: ReplayBuffer, count: int) -> SegmentPairs:
        schedule = self.schedule
        segments = buffer.sample_segments(2 * count, self.stored_length, self.rngs["segments"], schedule.recent_episodes)
        return SegmentPairs(segments.subset(np.arange(count)), segments.subset(np.arange(count, 2 * count)))

    def _labelled_pairs(self) -> SegmentPairs | None:
        """Already-labelled queries as pairs (k-center samplers measure distances to them)."""
        if self.preferences.num_labelled == 0:
            return None
        obs_1, act_1, obs_2, act_2, _ = self.preferences.training_arrays()

        def segments(obs: np.ndarray, act: np.ndarray) -> Segments:
            n, length = obs.shape[:2]
            return Segments(obs, act, np.zeros((n, length), np.float32), np.zeros(n, np.int64))

        return SegmentPairs(segments(obs_1, act_1), segments(obs_2, act_2))

    def _label(self, state: LoopState, queries: SegmentPairs, buffer: ReplayBuffer) -> np.ndarray:
        """Labels for ``queries``: stored ones (from before a crash) first, the teacher for the rest.

        A synthetic teacher is asked for the whole session even when some labels are stored, so
        its random stream advances as in the uninterrupted run; a costly (human) teacher is only
        asked for the missing ones. A teacher that asks a person (``asks_person``: a
        :class:`QueryTeacher`, ``reedrl.human``) is handed the queries; it keeps each answer
        durable itself and returns the answered pairs the log lacks.
        """
        teacher, preferences = self.teacher, self.preferences
        if teacher.asks_person:
            context = QueryContext(state.sessions, state.step, buffer, preferences, self.window)
            pairs, labels = cast(QueryTeacher, teacher).label_queries(queries, context)
            preferences.append(pairs, labels, step=state.step, session=state.sessions, teacher=teacher.name)
            return labels
        stored = preferences.session_labels(state.sessions)
        num_stored = min(len(stored), len(queries))
        if num_stored == len(queries) and teacher.costly:
            return stored[: len(queries)].copy()
        if teacher.costly:
            missing = queries.subset(np.arange(num_stored, len(queries)))
            fresh = label_stored_pairs(teacher, missing.first.true_rewards, missing.second.true_rewards, self.window)
            labels = np.concatenate([stored[:num_stored], fresh])
        else:
            labels = label_stored_pairs(teacher, queries.first.true_rewards, queries.second.true_rewards, self.window)
            labels[:num_stored] = stored[:num_stored]
        if num_stored < len(queries):
            new = queries.subset(np.arange(num_stored, len(queries)))
            preferences.append(new, labels[num_stored:], step=state.step, session=state.sessions, teacher=teacher.name)
        return labels
