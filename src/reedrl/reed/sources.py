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
    """``len(source)`` rows; an epoch is a permutation of some of them, served in slices.

    ``buffer_rows[i]`` is the replay-buffer ring row that row i starts at: the held-out split
    is a fixed function of it (:func:`held_out`), so a row held out once is held out for good.
    """

    buffer_rows: np.ndarray

    def __len__(self) -> int: ...

    def epoch(self, order: np.ndarray) -> Any:
        """Prepare one pass over the rows ``order`` (positions in ``[0, len)``)."""

    def batch(self, epoch: Any, start: int, stop: int) -> tuple[torch.Tensor, ...]:
        """Rows ``order[start:stop]`` of a prepared epoch, as device tensors."""

    def rows(self, rows: np.ndarray) -> tuple[torch.Tensor, ...]:
        """The given rows as device tensors (held-out evaluation)."""


class DeviceRows:
    """Aligned host arrays ``(count, ...)`` copied to ``device`` once; epochs are index_selects."""

    def __init__(self, arrays: tuple[np.ndarray, ...], buffer_rows: np.ndarray, device: torch.device) -> None:
        self.device, self.buffer_rows = device, np.asarray(buffer_rows, np.int64)
        self.data = tuple(torch.as_tensor(x, device=device) for x in arrays)
        if any(x.shape[0] != len(self.buffer_rows) for x in self.data):
            raise ValueError("DeviceRows: every array needs one row per buffer row")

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
        self, gather: Callable[[np.ndarray], tuple[np.ndarray, ...]], buffer_rows: np.ndarray, device: torch.device
    ) -> None:
        self.gather, self.device, self.buffer_rows = gather, device, np.asarray(buffer_rows, np.int64)

    def __len__(self) -> int:
        return len(self.buffer_rows)

    def rows(self, rows: np.ndarray) -> tuple[torch.Tensor, ...]:
        return tuple(torch.from_numpy(np.ascontiguousarray(x)).to(self.device) for x in self.gather(rows))

    def epoch(self, order: np.ndarray) -> np.ndarray:
        return order

    def batch(self, epoch: np.ndarray, start: int, stop: int) -> tuple[torch.Tensor, ...]:
        return self.rows(epoch[start:stop])


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def held_out(buffer_rows: np.ndarray, fraction: float, block: int = 1) -> np.ndarray:
    """Bool mask: which of ``buffer_rows`` (replay ring rows) belong to the held-out set.

    A fixed hash of the row's block ``row // block`` (splitmix64's finaliser, mapped to [0, 1))
    below ``fraction``: the same rows at every update and after a resume, so held-out rows are
    never trained on (a split redrawn per update would score rows trained on before). A block
    is held out or trained on whole (``reed.holdout_block``); about ``fraction`` of the blocks
    of any long contiguous range are held out.
    """
    if isinstance(block, bool) or not isinstance(block, int | np.integer) or block < 1:
        raise ValueError(f"held_out: block must be a positive integer, got {block!r}")
    with np.errstate(over="ignore"):
        z = (np.asarray(buffer_rows, np.uint64) // np.uint64(block)) * _GOLDEN + _GOLDEN
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * 2.0**-53 < fraction
