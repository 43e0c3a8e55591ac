"""Checkpoint files of ring-buffer arrays that only rewrite what changed.

A replay buffer's large arrays (observations, frames) change only where ``add`` writes, in
ring order. Each array is saved as fixed-size chunk files (``NAME.00000.npy``, ...); a chunk
that no ``add`` touched since the previous checkpoint is hard-linked from it instead of
written again, so a checkpoint costs about what was added since the last one, not the whole
buffer (1M image transitions are 7.5 GB). Files are never modified once written, so the
previous checkpoint may be deleted afterwards: the links keep the data. Where hard links are
not available the chunk is copied (correct, just not cheaper).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

CHUNK_BYTES = 32 * 2**20
"""Target size of one chunk file (the unit of rewriting)."""


def save_ring_array(
    directory: Path,
    name: str,
    stored: np.ndarray,
    capacity: int,
    total_added: int,
    previous: tuple[Path, int] | None = None,
) -> None:
    """Write ``stored`` (the first ``len(stored)`` ring rows) as chunk files into ``directory``.

    ``previous``: ``(directory, total_added)`` of the last checkpoint of the same buffer; its
    chunks that no write since then touched (ring rows of global indices
    ``[previous_total, total_added)``) are linked rather than rewritten.
    """
    row_bytes = max(1, stored.dtype.itemsize * int(np.prod(stored.shape[1:], dtype=np.int64)))
    rows_per_chunk = max(1, CHUNK_BYTES // row_bytes)
    layout = {"rows": len(stored), "rows_per_chunk": rows_per_chunk, "dtype": stored.dtype.str,
              "row_shape": list(stored.shape[1:])}
    num_chunks = -(-len(stored) // rows_per_chunk)
    dirty = _dirty_chunks(num_chunks, rows_per_chunk, capacity, total_added, layout, name, previous)
    for chunk in range(num_chunks):
        file = f"{name}.{chunk:05d}.npy"
        if not dirty[chunk] and previous is not None and _link_or_copy(previous[0] / file, directory / file):
            continue
        np.save(directory / file, stored[chunk * rows_per_chunk : (chunk + 1) * rows_per_chunk])
    (directory / f"{name}.chunks.json").write_text(json.dumps(layout))


def load_ring_array(directory: Path, name: str, target: np.ndarray) -> int:
    """Read the rows saved under ``name`` into ``target`` (from its start); returns their count.

    Also reads the single-file ``NAME.npy`` of checkpoints written before chunking.
    """
    single = directory / f"{name}.npy"
    if single.is_file():
        stored = np.load(single)
        target[: len(stored)] = stored
        return len(stored)
    layout = json.loads((directory / f"{name}.chunks.json").read_text())
    rows, per_chunk = layout["rows"], layout["rows_per_chunk"]
    if rows > len(target) or tuple(layout["row_shape"]) != target.shape[1:]:
        raise ValueError(f"{directory}: {name} holds {rows} rows of {layout['row_shape']}, "
                         f"which do not fit {target.shape}")
    for chunk in range(-(-rows // per_chunk)):
        part = np.load(directory / f"{name}.{chunk:05d}.npy")
        target[chunk * per_chunk : chunk * per_chunk + len(part)] = part
    return rows


def _dirty_chunks(
    num_chunks: int,
    rows_per_chunk: int,
    capacity: int,
    total_added: int,
    layout: dict,
    name: str,
    previous: tuple[Path, int] | None,
) -> np.ndarray:
    """Which chunks differ from the previous checkpoint's (all of them when unsure)."""
    dirty = np.ones(num_chunks, dtype=bool)
    if previous is None:
        return dirty
    previous_dir, previous_total = previous
    try:
        previous_layout = json.loads((previous_dir / f"{name}.chunks.json").read_text())
    except (OSError, ValueError):
        return dirty
    same_layout = all(previous_layout.get(k) == layout[k] for k in ("rows_per_chunk", "dtype", "row_shape"))
    written = total_added - previous_total
    if not same_layout or written < 0 or written >= capacity:
        return dirty
    dirty[:] = False
    start = previous_total % capacity
    # The written ring rows: [start, start + written), split where the ring wraps.
    for first, stop in ((start, min(start + written, capacity)), (0, max(0, start + written - capacity))):
        if stop > first:
            dirty[first // rows_per_chunk : (stop - 1) // rows_per_chunk + 1] = True
    return dirty


def _link_or_copy(source: Path, destination: Path) -> bool:
    """Hard-link ``source`` to ``destination`` (copy where links fail); False if it is missing."""
    if not source.is_file():
        return False
    try:
        os.link(source, destination)
    except OSError:
        shutil.copyfile(source, destination)
    return True
