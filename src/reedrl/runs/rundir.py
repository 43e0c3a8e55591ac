"""The run directory: resolved config, metrics, checkpoints written atomically, summary.

Layout::

    RUN/
      config.json        resolved RunConfig (+ reedrl version, git commit, seed)
      eval.csv           one row per evaluation
      episodes.csv       one row per training episode
      tb/                TensorBoard events
      preferences.log    durable preference dataset (reedrl.data.preferences)
      checkpoints/LATEST name of the newest complete checkpoint folder
      checkpoints/ckpt-000010000/{state.pt, buffer/}
      sittings.jsonl     one line per start or resume: when, at which step, commit, machine
      summary.json       written when the run finishes
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

import torch

from reedrl import __version__
from reedrl.errors import ReedrlError, RunDirectoryError
from reedrl.runs.config import RunConfig
from reedrl.runs.files import (
    CHECKPOINT_PREFIX,
    CHECKPOINTS_DIR,
    CONFIG_FILE,
    HUMAN_DIR,
    LATEST_FILE,
    PREFERENCES_FILE,
    SITTINGS_FILE,
    SUMMARY_FILE,
    TENSORBOARD_DIR,
)
from reedrl.utils.machine import describe_machine

MARKER_KEY = "reedrl_run"


def git_commit() -> str | None:
    """The commit of the reedrl checkout, when it is one."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def read_sittings(run: Path) -> list[dict[str, Any]]:
    """The sittings recorded in run folder ``run`` (its ``sittings.jsonl``, also in a copy of
    its logs), oldest first; [] for runs started before they were recorded."""
    path = Path(run) / SITTINGS_FILE
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _fsync_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temp file, fsync, rename)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class RunDirectory:
    """A run's folder. ``create`` for a new run (never overwrites), ``open`` to resume."""

    def __init__(self, path: Path, config: RunConfig) -> None:
        self.path, self.config = path, config

    # ------------------------------------------------------------------ lifecycle
    @classmethod
    def create(cls, path: Path, config: RunConfig) -> RunDirectory:
        path = Path(path)
        if path.exists() and any(path.iterdir()):
            if not cls.never_started(path):
                raise RunDirectoryError(f"run directory {path} already exists; resume it with --resume {path} or choose --name")
            shutil.rmtree(path)  # a run whose set-up failed (an older reedrl left them): nothing in it was paid for
        path.mkdir(parents=True, exist_ok=True)
        meta = {MARKER_KEY: __version__, "git_commit": git_commit(), "created": time.time(), "config": config.to_dict()}
        _fsync_write(path / CONFIG_FILE, json.dumps(meta, indent=2, sort_keys=True))
        return cls(path, config)

    @staticmethod
    def never_started(path: Path) -> bool:
        """Whether ``path`` is a run folder that holds nothing paid for: a config, perhaps logs and
        TensorBoard events, but no checkpoint, no preference log and no summary."""
        names = {p.name for p in Path(path).iterdir()}
        return CONFIG_FILE in names and not names & {CHECKPOINTS_DIR, PREFERENCES_FILE, SUMMARY_FILE, HUMAN_DIR}

    @classmethod
    def open(cls, path: Path) -> RunDirectory:
        path = Path(path)
        config_path = path / CONFIG_FILE
        if not path.is_dir():
            raise RunDirectoryError(f"cannot resume {path}: no such directory")
        if not config_path.is_file():
            raise RunDirectoryError(f"cannot resume {path}: no {CONFIG_FILE} (not a reedrl run directory)")
        try:
            meta = json.loads(config_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise RunDirectoryError(f"cannot resume {path}: {CONFIG_FILE} is corrupt ({exc})") from None
        if not isinstance(meta, dict) or MARKER_KEY not in meta or "config" not in meta:
            raise RunDirectoryError(f"cannot resume {path}: {CONFIG_FILE} is not a reedrl run config")
        try:
            config = RunConfig.from_dict(meta["config"])
        except (ReedrlError, TypeError, KeyError) as exc:
            raise RunDirectoryError(f"cannot resume {path}: invalid config ({exc})") from None
        return cls(path, config)

    # ------------------------------------------------------------------ paths
    @property
    def preferences_path(self) -> Path:
        return self.path / PREFERENCES_FILE

    @property
    def checkpoint_root(self) -> Path:
        return self.path / CHECKPOINTS_DIR

    @property
    def tensorboard_dir(self) -> Path:
        return self.path / TENSORBOARD_DIR

    # ------------------------------------------------------------------ checkpoints
    def latest_checkpoint(self) -> Path | None:
        pointer = self.checkpoint_root / LATEST_FILE
        if not pointer.is_file():
            return None
        folder = self.checkpoint_root / pointer.read_text().strip()
        if not (folder / "state.pt").is_file():
            raise RunDirectoryError(f"checkpoint {folder} named by {pointer} is missing or incomplete")
        return folder

    def latest_checkpoint_step(self) -> int:
        """The step of the newest checkpoint LATEST names (``ckpt-<step>``), 0 if there is none;
        read from the name alone, without loading or checking the checkpoint."""
        try:
            name = (self.checkpoint_root / LATEST_FILE).read_text().strip()
        except OSError:
            return 0
        prefix, _, step = name.partition(CHECKPOINT_PREFIX)
        return int(step) if not prefix and step.isdigit() else 0

    def save_checkpoint(self, step: int, state: dict[str, Any], buffer: Any) -> Path:
        """Write ``state`` (torch-serialisable) and the replay buffer, then flip ``LATEST``.

        A kill at any moment leaves either the previous or the new checkpoint as LATEST, never a
        half-written one. The buffer links its unchanged files from the previous checkpoint
        (``data.ring_files``), so a checkpoint writes about what was added since the last.
        """
        root = self.checkpoint_root
        root.mkdir(exist_ok=True)
        pointer = root / LATEST_FILE
        previous = root / pointer.read_text().strip() / "buffer" if pointer.is_file() else None
        name = f"{CHECKPOINT_PREFIX}{step:09d}"
        folder = root / name
        staging = root / f".staging-{name}"
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        buffer.save(staging / "buffer", previous=previous if previous is not None and previous.is_dir() else None)
        torch.save(state, staging / "state.pt")
        for file in staging.rglob("*"):
            if file.is_file():
                with open(file, "rb") as f:
                    os.fsync(f.fileno())
        shutil.rmtree(folder, ignore_errors=True)
        os.replace(staging, folder)
        _fsync_write(root / LATEST_FILE, name)
        for old in root.iterdir():
            if old.is_dir() and old.name != name:
                shutil.rmtree(old, ignore_errors=True)
        return folder

    # ------------------------------------------------------------------ metrics files
    def truncate_csv(self, filename: str, max_step: int | None = None, sessions: int | None = None) -> None:
        """Drop the rows a resume produces again: those logged after ``max_step``, or (per-session
        files) those of session ``sessions`` and later, whichever side of a session step the
        checkpoint was taken on (PEBBLE checkpoints before the session at its step, PrefPPO after)."""
        path = self.path / filename
        if not path.is_file():
            return
        with open(path, newline="") as f:
            rows = list(csv.DictReader(f))
            fields = rows[0].keys() if rows else None
        if fields is None:
            return
        kept = [r for r in rows if (max_step is None or int(float(r["step"])) <= max_step)
                and (sessions is None or int(float(r["session"])) < sessions)]
        tmp = path.with_name(f".{filename}.tmp")
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(fields))
            writer.writeheader()
            writer.writerows(kept)
        os.replace(tmp, path)

    # ------------------------------------------------------------------ sittings
    def record_sitting(self, step: int, resumed: bool) -> dict[str, Any]:
        """Append this process's sitting (start or resume at ``step``: time, reedrl commit and
        version, :func:`describe_machine`) to ``sittings.jsonl``, flushed to disk; returns it.
        A run resumed on another machine, or from another commit, says so here."""
        record = {
            "started": time.time(),
            "step": step,
            "resumed": resumed,
            "git_commit": git_commit(),
            "reedrl": __version__,
            "machine": describe_machine(),
        }
        with open(self.path / SITTINGS_FILE, "a") as f:
            f.write(json.dumps(record, sort_keys=True) + "\n")
            f.flush()
            os.fsync(f.fileno())
        return record

    def sittings(self) -> list[dict[str, Any]]:
        """The recorded sittings, oldest first (:func:`read_sittings`)."""
        return read_sittings(self.path)

    def write_summary(self, summary: dict[str, Any]) -> None:
        _fsync_write(self.path / SUMMARY_FILE, json.dumps(summary, indent=2, sort_keys=True))
