"""Image frames beside the replay buffer, each stored once.

A transition's next frame is the following transition's frame within the same episode, so
only the frame of each transition's observation is stored, at the transition's buffer index;
an episode's last transition keeps its next frame in a small side array (one slot per stored
episode end). 1M transitions of 3x50x50 uint8 thus take 7.5 GB plus ~7.5 MB for the ends of
1000-step episodes, instead of 15 GB for ``obs`` and ``next_obs`` frames.

The store is a ring of ``capacity`` written in the same order as ``ReplayBuffer.add``, so a
buffer index names the same transition in both.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from reedrl.data.ring_files import load_ring_array, save_ring_array
from reedrl.errors import ConfigError

_NO_SLOT = -1


class FrameStore:
    """uint8 frames ``frame_shape`` (e.g. ``(3, 50, 50)``) for a ring of ``capacity`` transitions.

    ``add(frame, next_frame)`` once per transition; ``next_frame`` is the frame after the
    transition's step, given only when the transition ends its episode (``None`` otherwise:
    the next add supplies it).
    """

    def __init__(self, capacity: int, frame_shape: tuple[int, ...]) -> None:
        if not isinstance(capacity, int) or capacity <= 0:
            raise ConfigError(f"capacity must be a positive integer, got {capacity!r}")
        frame_shape = tuple(int(d) for d in frame_shape)
        if not frame_shape or min(frame_shape) <= 0:
            raise ConfigError(f"frame_shape must be non-empty and positive, got {frame_shape}")
        self.capacity, self.frame_shape = capacity, frame_shape
        self._frames = np.zeros((capacity, *frame_shape), dtype=np.uint8)
        # Side-array slot holding the episode-final next frame of each index, or _NO_SLOT.
        self._end_slot = np.full(capacity, _NO_SLOT, dtype=np.int32)
        # Ends are written and overwritten in ring order, so the slots form a FIFO ring too;
        # it starts small (about one slot per 1000 steps) and doubles when every slot is live.
        num_slots = max(1, capacity // 1000)
        self._end_frames = np.zeros((num_slots, *frame_shape), dtype=np.uint8)
        self._slot_owner = np.full(num_slots, -1, dtype=np.int64)  # global transition index
        self._next_slot = 0
        self.total_added = 0

    # ------------------------------------------------------------------ writing
    def __len__(self) -> int:
        return min(self.total_added, self.capacity)

    def add(self, frame: np.ndarray, next_frame: np.ndarray | None) -> None:
        """Store one transition's frame; ``next_frame`` iff the transition ends its episode."""
        self._check_frame(frame, "frame")
        if next_frame is not None:
            self._check_frame(next_frame, "next_frame")
        i = self.total_added % self.capacity
        self._frames[i] = frame
        self._end_slot[i] = _NO_SLOT  # an end stored here before is overwritten with it
        if next_frame is not None:
            slot = self._claim_slot()
            self._end_frames[slot] = next_frame
            self._slot_owner[slot] = self.total_added
            self._end_slot[i] = slot
        self.total_added += 1

    def _claim_slot(self) -> int:
        """Next ring slot, growing the side array when its occupant is still in the buffer."""
        slot = self._next_slot
        owner = self._slot_owner[slot]  # -1: never used
        # Live transitions after this add: global indices [total_added - capacity + 1, total_added].
        if owner >= 0 and owner >= self.total_added - self.capacity + 1:
            slot = self._grow()
        self._next_slot = (slot + 1) % len(self._slot_owner)
        return slot

    def _grow(self) -> int:
        """Double the side array, keeping live ends in age order at its front; -> first free slot."""
        old_count = len(self._slot_owner)
        # Every slot is live here (FIFO ring: the oldest occupant is the one at _next_slot).
        order = (self._next_slot + np.arange(old_count)) % old_count
        frames = np.zeros((2 * old_count, *self.frame_shape), dtype=np.uint8)
        owners = np.full(2 * old_count, -1, dtype=np.int64)
        frames[:old_count] = self._end_frames[order]
        owners[:old_count] = self._slot_owner[order]
        self._end_frames, self._slot_owner = frames, owners
        self._end_slot[owners[:old_count] % self.capacity] = np.arange(old_count, dtype=np.int32)
        return old_count

    # ------------------------------------------------------------------ reading
    def frames(self, index: np.ndarray) -> np.ndarray:
        """Frames of the transitions' observations: ``index (...)`` -> uint8 ``(..., *frame_shape)``."""
        index = self._check_index(index)
        return self._frames[index]

    def next_frames(self, index: np.ndarray) -> np.ndarray:
        """Frames of the transitions' next observations: ``index (...)`` -> ``(..., *frame_shape)``.

        The newest transition's next frame, mid-episode, is not known until the next ``add``:
        asking for it raises ``ValueError``.
        """
        index = self._check_index(index)
        slot = self._end_slot[index]
        is_end = slot != _NO_SLOT
        newest = (self.total_added - 1) % self.capacity
        if np.any(~is_end & (index == newest)):
            raise ValueError(
                f"next frame of the newest transition (index {newest}) is not stored yet: "
                "its episode is still running"
            )
        out = self._frames[(index + 1) % self.capacity]
        out[is_end] = self._end_frames[slot[is_end]]
        return out

    def next_frame_known(self, index: np.ndarray) -> np.ndarray:
        """bool ``(...)``: whether :meth:`next_frames` can answer for each index (False only for
        the newest transition while its episode is still running)."""
        index = self._check_index(index)
        newest = (self.total_added - 1) % self.capacity
        return (self._end_slot[index] != _NO_SLOT) | (index != newest)

    @property
    def stored(self) -> np.ndarray:
        """The frames of every stored transition's observation, ``(len, *frame_shape)`` uint8,
        by buffer index: a view (no copy, do not write to it), as ``ReplayBuffer.obs[:len]``."""
        return self._frames[: len(self)]

    @property
    def bytes_per_transition(self) -> float:
        """Bytes held per transition slot at full capacity, side array at its current size."""
        return self.nbytes / self.capacity

    @property
    def nbytes(self) -> int:
        """Bytes held by the store's arrays."""
        return sum(
            a.nbytes for a in (self._frames, self._end_slot, self._end_frames, self._slot_owner)
        )

    # ------------------------------------------------------------------ persistence
    def save(self, directory: Path, previous: Path | None = None) -> None:
        """Write the stored frames into ``directory`` (created); frames not written since the
        save into ``previous`` are linked from there instead of rewritten (``ring_files``)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        size = len(self)
        since = None
        if previous is not None and (previous / "frames_meta.json").is_file():
            before = json.loads((previous / "frames_meta.json").read_text())
            if before["capacity"] == self.capacity and tuple(before["frame_shape"]) == self.frame_shape:
                since = (previous, int(before["total_added"]))
        save_ring_array(directory, "frames", self._frames[:size], self.capacity, self.total_added, since)
        np.save(directory / "end_slot.npy", self._end_slot[:size])
        np.save(directory / "end_frames.npy", self._end_frames)
        np.save(directory / "slot_owner.npy", self._slot_owner)
        meta = {
            "capacity": self.capacity,
            "frame_shape": list(self.frame_shape),
            "total_added": self.total_added,
            "next_slot": self._next_slot,
        }
        (directory / "frames_meta.json").write_text(json.dumps(meta))

    @classmethod
    def load(cls, directory: Path) -> FrameStore:
        """Rebuild a store written by :meth:`save`."""
        directory = Path(directory)
        meta = json.loads((directory / "frames_meta.json").read_text())
        store = cls(meta["capacity"], tuple(meta["frame_shape"]))
        rows = load_ring_array(directory, "frames", store._frames)
        store._end_slot[:rows] = np.load(directory / "end_slot.npy")
        store._end_frames = np.load(directory / "end_frames.npy")
        store._slot_owner = np.load(directory / "slot_owner.npy")
        store._next_slot = meta["next_slot"]
        store.total_added = meta["total_added"]
        return store

    # ------------------------------------------------------------------ checks
    def _check_frame(self, frame: np.ndarray, name: str) -> None:
        if frame.shape != self.frame_shape or frame.dtype != np.uint8:
            raise ValueError(
                f"{name}: expected uint8 {self.frame_shape}, got {frame.dtype} {frame.shape}"
            )

    def _check_index(self, index: np.ndarray) -> np.ndarray:
        index = np.asarray(index)
        if not np.issubdtype(index.dtype, np.integer):
            raise ValueError(f"index must be integers, got {index.dtype}")
        if index.size and (index.min() < 0 or index.max() >= len(self)):
            raise ValueError(f"index out of range [0, {len(self)})")
        return index
