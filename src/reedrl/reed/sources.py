"""Where a self-supervised task's minibatches come from: rows of the replay buffer.

A task's dataset is ``count`` aligned rows (e.g. ``(s_t, a_t, s_{t+k})``). Two ways to serve
them, both behind :class:`BatchSource`:

- :class:`DeviceRows` gathers every row onto the device once per update and permutes it once
  per epoch, so a step only slices (state observations: a few hundred bytes a row, and the
  paper's batch of 12 makes per-step overhead dominant).
- :class:`GatheredRows` gathers each batch from host arrays when it is needed (frames: 7.5 kB
  a row as uint8, so a 500k-row dataset would not fit on a device as a copy). Frames cross to
  the device as uint8; the conv encoder scales them there.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
import torch


class BatchSource(Protocol):
    """``len(source)`` rows; an epoch is a permutation of some of them, served in slices."""

    def __len__(self) -> int: ...

    def epoch(self, order: np.ndarray) -> Any:
        """Prepare one pass over the rows ``order`` (positions in ``[0, len)``)."""

    def batch(self, epoch: Any, start: int, stop: int) -> tuple[torch.Tensor, ...]:
        """Rows ``order[start:stop]`` of a prepared epoch, as device tensors."""

    def rows(self, rows: np.ndarray) -> tuple[torch.Tensor, ...]:
        """The given rows as device tensors (held-out evaluation)."""


class DeviceRows:
    """Aligned host arrays ``(count, ...)`` copied to ``device`` once; epochs are index_selects."""

    def __init__(self, arrays: tuple[np.ndarray, ...], device: torch.device) -> None:
        self.device = device
        self.data = tuple(torch.as_tensor(x, device=device) for x in arrays)

    def __len__(self) -> int:
        return int(self.data[0].shape[0])

    def rows(self, rows: np.ndarray) -> tuple[torch.Tensor, ...]:
        picked = torch.as_tensor(rows, device=self.device)
        return tuple(x.index_select(0, picked) for x in self.data)

    def epoch(self, order: np.ndarray) -> tuple[torch.Tensor, ...]:
        return self.rows(order)

    def batch(self, epoch: tuple[torch.Tensor, ...], start: int, stop: int) -> tuple[torch.Tensor, ...]:
        return tuple(x[start:stop] for x in epoch)


class GatheredRows:
    """``gather(rows) -> host arrays`` called per batch; results moved to ``device`` as they are."""

    def __init__(
        self, gather: Callable[[np.ndarray], tuple[np.ndarray, ...]], count: int, device: torch.device
    ) -> None:
        self.gather, self.count, self.device = gather, count, device

    def __len__(self) -> int:
        return self.count

    def rows(self, rows: np.ndarray) -> tuple[torch.Tensor, ...]:
        return tuple(torch.from_numpy(np.ascontiguousarray(x)).to(self.device) for x in self.gather(rows))

    def epoch(self, order: np.ndarray) -> np.ndarray:
        return order

    def batch(self, epoch: np.ndarray, start: int, stop: int) -> tuple[torch.Tensor, ...]:
        return self.rows(epoch[start:stop])
