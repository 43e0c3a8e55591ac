"""Extension points of the preference loops (PEBBLE and PrefPPO).

Auxiliary tasks (REED), alternative reward trainers (SURF, MRN) and reward bonuses (RUNE)
plug in here instead of subclassing a loop; both loops run their sessions through the one
:class:`reedrl.algorithms.session.FeedbackSession`, which the loops reach through their
:class:`reedrl.algorithms.preference.PreferenceLearner`:

- a :class:`LoopHook` runs code at fixed points of a feedback session;
- the reward trainer is a component of the session (:class:`RewardTrainer`);
- the reward the buffer is relabelled with is :meth:`LoopHook.relabel_fn`'s business when a
  hook returns one (first hook wins), else the reward ensemble's mean;
- an exploration bonus on the learned reward (RUNE, :class:`reedrl.rewards.rune.RuneBonus`)
  is the preference learner's ``bonus``: it scores each stored transition (reward and bonus),
  rescores the buffer at each relabel, and weights the bonus when a batch is drawn.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from reedrl.data.preferences import PreferenceDataset
    from reedrl.data.replay import ReplayBuffer, RewardFunction
    from reedrl.data.unlabelled import UnlabelledPool
    from reedrl.rewards import RewardEnsemble


@dataclass(frozen=True)
class SessionContext:
    """What a hook may look at during a feedback session (read the buffer, train the model)."""

    step: int
    session: int
    buffer: ReplayBuffer
    reward_model: RewardEnsemble
    preferences: PreferenceDataset
    rng: np.random.Generator


class LoopHook:
    """Base class with no-op hook points; override the ones you need. Each returns metrics."""

    def before_reward_update(self, context: SessionContext) -> dict[str, float]:
        """Runs before queries are selected (REED trains its SPR task here, paper Alg. 1)."""
        return {}

    def after_reward_update(self, context: SessionContext) -> dict[str, float]:
        """Runs after the reward model is trained, before the buffer is relabelled."""
        return {}

    def relabel_fn(self, context: SessionContext) -> RewardFunction | None:
        """A reward function to relabel the buffer with instead of the ensemble mean. It is
        given what the reward model observes: states, or uint8 frames for a pixel reward model."""
        return None

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class RewardTrainer(Protocol):
    """Trains the reward model on the labelled preferences; implementations by name in
    :mod:`reedrl.rewards.trainers` (``bt``; ``surf``, whose ``train`` also takes the session's
    ``unlabelled=`` pool segments; ``mrn``, Bradley-Terry plus the loop's bilevel step).

    Three attributes tell the feedback session what data the trainer wants, so that it needs
    no knowledge of any trainer's class: ``window``, ``pool`` and ``unlabelled_per_query``.
    """

    @property
    def window(self) -> int:
        """Steps stored on each side of a query's labelled ``l`` steps: the stored segments have
        ``l + 2 window`` steps and the teacher labels their centre (SURF's w); 0 for a trainer
        that learns from the labelled steps only."""
        ...

    @property
    def pool(self) -> UnlabelledPool | None:
        """Unlabelled pairs the session adds to after each session's labelled ones, whose
        segments ``train`` then receives as ``unlabelled=`` (SURF); None: it wants none."""
        ...

    @property
    def unlabelled_per_query(self) -> int:
        """Pairs the session adds to ``pool`` per query it asks (SURF's ``inv_label_ratio``);
        0 without a pool."""
        ...

    def train(
        self,
        obs_1: np.ndarray,
        act_1: np.ndarray,
        obs_2: np.ndarray,
        act_2: np.ndarray,
        labels: np.ndarray,
        batch_size: int | None = None,
    ) -> dict[str, float]: ...

    def state_dict(self) -> dict: ...

    def load_state_dict(self, state: dict) -> None: ...


class RewardBonus(Protocol):
    """An exploration bonus on the learned reward (``bonus``; RUNE's
    :class:`reedrl.rewards.rune.RuneBonus`): agents train on ``r_hat + weight(step) * bonus``.
    An optional ``metric_prefix`` names its relabel metrics (``PREFIX/beta``, ``PREFIX/bonus_mean``)."""

    def score(self, reward_model: RewardEnsemble, obs: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(r_hat (N,), bonus (N,))`` float32 of ``N`` (s, a) rows, obs as the model observes them."""
        ...

    def weight(self, step: int) -> float:
        """The bonus's weight at environment step ``step``."""
        ...

