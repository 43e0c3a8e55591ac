"""What every training loop (PEBBLE/SAC, PrefPPO/PPO) shares: the part of its schedule that
is the run's length, checkpoints and evaluations, and the counters saved in its checkpoints.

The loops never see the run config: ``reedrl.runs.train`` builds each loop's schedule
(:class:`reedrl.algorithms.pebble.PebbleSchedule`, :class:`reedrl.algorithms.prefppo.PPOSchedule`)
from it, as imitation's trainers receive their parts rather than how they were configured.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class LoopSchedule:
    """The length of a run and when it is checkpointed and evaluated."""

    steps: int
    """Environment steps of the run (summed over envs for PrefPPO)."""
    seed: int
    """The run seed: episode and evaluation reset seeds derive from it."""
    checkpoint_every: int
    """Steps between checkpoints (taken at the next clean boundary: an episode's end for
    PEBBLE, a rollout where every env was just reset for PrefPPO)."""
    eval_every: int
    """Steps between evaluations."""
    eval_episodes: int
    """Deterministic episodes per evaluation."""


@dataclass
class LoopState:
    """Counters of a loop; saved in every checkpoint (``loop``). PEBBLE's state as it is;
    PrefPPO's adds its own (:class:`reedrl.algorithms.prefppo.PrefPPOState`)."""

    step: int = 0
    episode: int = 0
    sessions: int = 0
    """Feedback sessions whose reward the loop has used (PEBBLE: counted after the relabel)."""
    feedback_used: int = 0
    """Queries asked so far, skipped ones included (what the budget counts)."""
    feedback_labelled: int = 0
    """Queries labelled so far (not skipped)."""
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


Callback = Callable[[str, Any, dict[str, Any]], None]
"""Called with an event name (``step``, ``episode``, ``eval``, ``session``, ``checkpoint``,
``update``), the loop's state (a :class:`LoopState`) and the event's data."""
