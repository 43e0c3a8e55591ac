"""The teacher interface: whoever labels preference queries (synthetic or human)."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Teacher(Protocol):
    """Labels pairs of segments.

    Labels are floats: ``1.0`` the first segment is preferred, ``0.0`` the second, ``0.5``
    both equally, ``nan`` skipped (the query is discarded; SPEC.md "Synthetic teachers" 1).

    ``costly`` tells the loop whether a label is expensive to obtain. Synthetic teachers are
    not (``False``): on resume the loop may simply relabel. A human teacher is (``True``): on
    resume the loop only asks for labels that are missing from the checkpoint.
    """

    name: str
    costly: bool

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
