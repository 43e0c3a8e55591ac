"""One logger for a run: CSV files for evaluations and episodes, TensorBoard for scalars."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from reedrl.runs.files import TENSORBOARD_DIR


class RunLogger:
    """Components return metric dicts with namespaced keys (``train/``, ``reward/``, ...); the
    loop hands them here. CSV rows are flushed at once so a kill loses nothing logged."""

    def __init__(self, directory: Path, purge_step: int | None = None, tensorboard: bool = True) -> None:
        self.directory = directory
        self._writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(directory / TENSORBOARD_DIR), purge_step=purge_step)
        self._csv_fields: dict[str, list[str]] = {}

    def scalars(self, metrics: dict[str, float], step: int) -> None:
        if self._writer is None:
            return
        for key, value in metrics.items():
            if isinstance(value, (int, float)) and math.isfinite(value):
                self._writer.add_scalar(key, value, step)

    def row(self, filename: str, row: dict[str, Any]) -> None:
        """Append ``row`` to ``filename`` (header from the first row ever written to the file)."""
        path = self.directory / filename
        fields = self._csv_fields.get(filename)
        if fields is None:
            if path.is_file() and path.stat().st_size > 0:
                with open(path, newline="") as f:
                    fields = next(csv.reader(f))
            else:
                fields = list(row)
                with open(path, "w", newline="") as f:
                    csv.writer(f).writerow(fields)
            self._csv_fields[filename] = fields
        with open(path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=fields, extrasaction="ignore").writerow(row)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
