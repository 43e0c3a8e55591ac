"""Carry a CPU protocol's unfinished runs from one session (or machine) to the next through git.

A session ends with its processes and every ignored file (``runs/``) gone; only what is committed
survives. A run longer than one session (SURF's cpu-mini runs take 4-5 h of one core) would
otherwise start again from step 0 in every session and never finish. So:

    python scripts/carry_runs.py pack PROTOCOL     # at the end of a session, the sweep paused
                                                   # (kill -STOP) or stopped; then commit
    python scripts/carry_runs.py unpack PROTOCOL   # scripts/run-cpu-mini.sh does this first

``pack`` writes each unfinished run that has a checkpoint to
``benchmarks/results/PROTOCOL/unfinished/TASK/RUN.tar.xz``: the run folder as the resume needs it
(config, metric files, preference log, the newest checkpoint with its replay buffer), without
TensorBoard events, which the resumed run writes anew. It drops archives of runs that have
finished since. ``unpack`` puts an archive back under ``runs/PROTOCOL/TASK/RUN`` unless the
folder there is finished or holds a checkpoint at least as new, so it never moves a run back.
The checkpoint is the run's exact state: a carried run resumes as if it had never stopped.

An archive is mostly incompressible (network weights, Adam moments, float observations): 8-15 MiB
for a cpu-mini run, and git keeps every version. So ``pack`` carries only runs whose checkpoint
holds at least ``--min-minutes`` (20) of run time; restarting a shorter one costs less than that.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tarfile
from pathlib import Path

from reedrl.runs.rundir import RunDirectory

ROOT = Path(__file__).resolve().parent.parent
ARCHIVE_SUFFIX = ".tar.xz"
LEFT_OUT = {"tb"}  # TensorBoard events: large, rewritten by the resumed run
MIN_MINUTES = 20.0


def checkpoint_step(run: Path) -> int:
    """The step of the checkpoint ``checkpoints/LATEST`` names, 0 when there is none."""
    return RunDirectory(run, config=None).latest_checkpoint_step()  # reads only the folder


def unfinished_runs(runs_root: Path) -> list[Path]:
    """Run folders (``TASK/RUN``) that have a checkpoint and no ``summary.json``."""
    return sorted(
        p.parent.parent
        for p in runs_root.glob("*/*/checkpoints/LATEST")
        if not (p.parent.parent / "summary.json").is_file() and checkpoint_step(p.parent.parent) > 0
    )


def _latest_checkpoint(run: Path) -> Path:
    return run / "checkpoints" / (run / "checkpoints" / "LATEST").read_text().strip()


def recorded_minutes(run: Path) -> float:
    """The run time the newest checkpoint holds (the loop's ``wall_time``), in minutes."""
    import torch

    state = torch.load(_latest_checkpoint(run) / "state.pt", map_location="cpu", weights_only=False)
    return float(state["loop"].get("wall_time", 0.0)) / 60


def _archive_members(run: Path) -> list[Path]:
    latest = _latest_checkpoint(run).name
    members = [p for p in run.iterdir() if p.name not in LEFT_OUT | {"checkpoints"}]
    return [*members, run / "checkpoints" / "LATEST", run / "checkpoints" / latest]


def pack(root: Path, protocol: str, min_minutes: float = MIN_MINUTES) -> list[Path]:
    """Archive the unfinished runs of ``runs/PROTOCOL`` that hold ``min_minutes`` of run time;
    drop archives of finished runs."""
    runs_root, carried = root / "runs" / protocol, root / "benchmarks" / "results" / protocol / "unfinished"
    finished_logs = root / "benchmarks" / "results" / protocol / "runs"
    written = []
    for run in unfinished_runs(runs_root):
        relative = run.relative_to(runs_root)
        minutes = recorded_minutes(run)
        if minutes < min_minutes:
            print(f"not carried: {relative} at step {checkpoint_step(run)} ({minutes:.1f} min of run time, "
                  f"under --min-minutes {min_minutes:g})")
            continue
        archive = carried / relative.parent / f"{relative.name}{ARCHIVE_SUFFIX}"
        archive.parent.mkdir(parents=True, exist_ok=True)
        partial = archive.with_name(f".{archive.name}.partial")
        with tarfile.open(partial, "w:xz") as tar:
            for member in _archive_members(run):
                tar.add(member, arcname=str(member.relative_to(run)))
        partial.replace(archive)
        written.append(archive)
        print(f"packed {relative} at step {checkpoint_step(run)}: {archive.relative_to(root)} "
              f"({archive.stat().st_size / 2**20:.1f} MiB)")
    for archive in sorted(carried.glob(f"*/*{ARCHIVE_SUFFIX}")) if carried.is_dir() else []:
        relative = Path(archive.parent.name) / archive.name.removesuffix(ARCHIVE_SUFFIX)
        if (runs_root / relative / "summary.json").is_file() or (finished_logs / relative / "summary.json").is_file():
            archive.unlink()
            print(f"dropped {archive.relative_to(root)}: the run has finished")
    return written


def unpack(root: Path, protocol: str) -> list[Path]:
    """Put carried runs back under ``runs/PROTOCOL`` where that moves them forward."""
    runs_root, carried = root / "runs" / protocol, root / "benchmarks" / "results" / protocol / "unfinished"
    restored = []
    for archive in sorted(carried.glob(f"*/*{ARCHIVE_SUFFIX}")) if carried.is_dir() else []:
        relative = Path(archive.parent.name) / archive.name.removesuffix(ARCHIVE_SUFFIX)
        destination = runs_root / relative
        if (destination / "summary.json").is_file():
            continue
        staging = destination.with_name(f".carry-{destination.name}")
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        with tarfile.open(archive) as tar:
            tar.extractall(staging, filter="data")
        step = checkpoint_step(staging)
        if checkpoint_step(destination) >= step:
            shutil.rmtree(staging)
            continue
        shutil.rmtree(destination, ignore_errors=True)
        staging.rename(destination)
        restored.append(destination)
        print(f"restored {relative} at step {step} from {archive.relative_to(root)}")
    return restored


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=["pack", "unpack"])
    parser.add_argument("protocol", help="a protocol file's name: benchmarks/protocols/PROTOCOL.yaml")
    parser.add_argument("--min-minutes", type=float, default=MIN_MINUTES,
                        help=f"pack: carry only runs whose checkpoint holds this much run time (default {MIN_MINUTES:g})")
    parser.add_argument("--root", type=Path, default=ROOT, help="the checkout (default: this script's)")
    args = parser.parse_args(argv)
    if not (args.root / "benchmarks" / "protocols" / f"{args.protocol}.yaml").is_file():
        print(f"carry_runs.py: protocol: no benchmarks/protocols/{args.protocol}.yaml", file=sys.stderr)
        return 2
    if args.action == "pack":
        pack(args.root, args.protocol, args.min_minutes)
    else:
        unpack(args.root, args.protocol)
    return 0


if __name__ == "__main__":
    sys.exit(main())
