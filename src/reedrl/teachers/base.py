"""The teacher interface: whoever labels preference queries (synthetic or human)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from reedrl.data.preferences import PreferenceDataset
    from reedrl.data.replay import ReplayBuffer
    from reedrl.data.segments import SegmentPairs


@runtime_checkable
class Teacher(Protocol):
    """Labels pairs of segments.

    Labels are floats: ``1.0`` the first segment is preferred, ``0.0`` the second, ``0.5``
    both equally, ``nan`` skipped (the query is discarded; SPEC.md "Synthetic teachers" 1).

    ``costly`` tells the loop whether a label is expensive to obtain. Synthetic teachers are
    not (``False``): on resume the loop may simply relabel. A human teacher is (``True``): on
    resume the loop only asks for labels that are missing from the checkpoint.

    ``asks_person`` tells the feedback session how to ask: ``False``, with the segments'
    ground-truth rewards (:meth:`label`); ``True``, a person who watches the queries themselves
    (the teacher is then also a :class:`QueryTeacher`, asked through
    :meth:`QueryTeacher.label_queries`).
    """

    name: str
    costly: bool
    asks_person: bool

    def label(self, rewards_1: np.ndarray, rewards_2: np.ndarray) -> np.ndarray:
        """``(N, H)`` ground-truth per-step rewards of each segment -> ``(N,)`` float labels."""
        ...

    def update_reference(self, mean_episode_return: float) -> None:
        """Tell the teacher the mean ground-truth return of recent training episodes."""
        ...

    def state_dict(self) -> dict[str, Any]:
        """JSON-serialisable state (random stream, thresholds) for checkpoint/resume."""
        ...

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned; the label stream then continues exactly."""
        ...


@dataclass(frozen=True)
class QueryContext:
    """What a :class:`QueryTeacher` sees of the session that asks it."""

    session: int
    step: int
    buffer: ReplayBuffer
    """The loop's buffer (the human teacher reads the segments' simulator states from it)."""
    preferences: PreferenceDataset
    """The durable log: what is in it is never returned again."""
    window: int = 0
    """Steps stored on each side of the part a teacher judges (SURF's l + 2w segments, whose
    centre l is labelled): clips show only the centre."""


@runtime_checkable
class QueryTeacher(Protocol):
    """A teacher that labels the queries themselves rather than their rewards: a person who
    watches clips (:class:`reedrl.human.teacher.HumanTeacher`), whose ``asks_person`` is True.
    The feedback session asks it instead of :meth:`Teacher.label`.

    Its labels need not belong to this session's queries: a person may answer after the
    session moved on (``human.mode=async``), so it returns the labelled pairs the log lacks.
    """

    def label_queries(self, queries: SegmentPairs, context: QueryContext) -> tuple[SegmentPairs, np.ndarray]:
        """Ask ``queries`` ``(M pairs)``; return ``(pairs, labels (N,))``: every answered pair
        not yet in ``context.preferences`` (this session's and earlier ones'), labels as
        :class:`Teacher`'s."""
        ...
