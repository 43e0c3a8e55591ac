"""A run directory's files in a canonical form: what must be equal between two runs of the same
config (a resumed one, a golden one) once timing, the machine and the sittings are set aside."""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

TIMING_COLUMNS = ("wall_time",)
"""CSV columns that measure time, besides every ``time/*`` and ``*/seconds`` column (REED's)."""
SUMMARY_TIMING = ("wall_time_s", "cpu_time_s", "wall_time_this_session_s", "sittings", "machine")
CONFIG_VOLATILE = ("created", "git_commit")
STATE_TIMING = ("wall_time", "cpu_time")
SKIPPED = ("tb", "sittings.jsonl")
"""TensorBoard events hold wall times; ``sittings.jsonl`` is one line per sitting by design."""


def _csv(path: Path) -> str:
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    kept = [{k: v for k, v in row.items() if not _is_timing(k)} for row in rows]
    return json.dumps(kept, indent=0)


def _is_timing(column: str) -> bool:
    return column in TIMING_COLUMNS or column.startswith("time/") or column.endswith("/seconds")


def _digest_state(value: Any, hasher: Any) -> None:
    if isinstance(value, dict):
        for key in sorted(value, key=str):
            if key in STATE_TIMING:
                continue
            hasher.update(repr(key).encode())
            _digest_state(value[key], hasher)
    elif isinstance(value, (list, tuple)):
        hasher.update(f"[{len(value)}".encode())
        for item in value:
            _digest_state(item, hasher)
    elif isinstance(value, torch.Tensor):
        tensor = value.detach().cpu().contiguous()
        hasher.update(f"{tensor.dtype}{tuple(tensor.shape)}".encode())
        hasher.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes() if tensor.numel() else b"")
    elif isinstance(value, np.ndarray):
        hasher.update(f"{value.dtype}{value.shape}".encode())
        hasher.update(np.ascontiguousarray(value).tobytes())
    else:
        hasher.update(repr(value).encode())


def canonical_text(run: Path, name: Path) -> str:
    """File ``name`` of ``run`` as comparable text: CSVs and JSON without their timing fields;
    torch files as a digest of their tensors and values (timing aside); anything else as the
    sha256 of its bytes."""
    path = run / name
    if path.suffix == ".csv":
        return _csv(path)
    if path.name == "config.json":
        return json.dumps({k: v for k, v in json.loads(path.read_text()).items() if k not in CONFIG_VOLATILE}, indent=1, sort_keys=True)
    if path.name == "summary.json":
        return json.dumps({k: v for k, v in json.loads(path.read_text()).items() if k not in SUMMARY_TIMING}, indent=1, sort_keys=True)
    if path.suffix == ".pt":
        hasher = hashlib.sha256()
        _digest_state(torch.load(path, map_location="cpu", weights_only=False), hasher)
        return "torch " + hasher.hexdigest()
    return "sha256 " + hashlib.sha256(path.read_bytes()).hexdigest()


def canonical_files(run: Path) -> dict[str, str]:
    """``{relative path: canonical text}`` of every file of ``run`` but :data:`SKIPPED`."""
    run = Path(run)
    names = sorted(p.relative_to(run) for p in run.rglob("*") if p.is_file() and p.relative_to(run).parts[0] not in SKIPPED)
    return {str(name): canonical_text(run, name) for name in names}
