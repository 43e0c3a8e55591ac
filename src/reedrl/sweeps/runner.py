"""``reedrl sweep``: check a spec, then run its runs on a backend with a live summary.

Runs start in the spec's order as slots free up; a reward-reuse run waits for its source run
and fails (without starting) when the source failed. One failed run never stops the others.
Ctrl-C, SIGTERM and SIGHUP terminate the running subprocesses; running the same command again
skips finished runs and resumes the rest. Exit code: 0 when every run finished, 1 when any
failed, 128 + the signal number when interrupted.
"""

from __future__ import annotations

import concurrent.futures
import shlex
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from reedrl.errors import ConfigError, RunDirectoryError
from reedrl.sweeps.backends import (
    BACKENDS,
    Backend,
    RunJob,
    RunOutcome,
    local_workers,
    log_locked,
    make_backend,
)
from reedrl.sweeps.spec import (
    LOG_DIR,
    SUMMARY_FILE,
    SweepRun,
    SweepSpec,
    describe_estimate,
    estimate_compute,
    expand,
    log_path,
    python_command,
    run_state,
    sweep_out,
)

EXIT_FAILED = 1
POLL_S = 1.0


class _Interrupted(KeyboardInterrupt):
    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class LiveSummary:
    """``[name] 3/12 done, 2 running, 1 failed, 6 pending``: redrawn in place on a terminal,
    printed as a new line whenever it changes otherwise; events go on lines of their own."""

    def __init__(self, name: str, total: int, stream: TextIO) -> None:
        self.name, self.total, self.stream = name, total, stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self._line = ""

    def event(self, text: str) -> None:
        if self.tty:
            self.stream.write(f"\r\x1b[K{text}\n{self._line}")
        else:
            self.stream.write(f"{text}\n")
        self.stream.flush()

    def update(self, done: int, running: int, failed: int, pending: int) -> None:
        line = f"[{self.name}] {done}/{self.total} done, {running} running, {failed} failed, {pending} pending"
        if line == self._line:
            return
        self._line = line
        self.stream.write(f"\r\x1b[K{line}" if self.tty else f"{line}\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self._line:
            self.stream.write("\n")
            self.stream.flush()


@dataclass
class SweepResult:
    """What happened to each run: ``finished``, ``skipped`` (already done), ``failed``, ``stopped``."""

    states: dict[str, str] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    resumed: set[str] = field(default_factory=set)
    interrupted: int | None = None
    """The signal that stopped the sweep, if one did."""
    total: int = 0

    def count(self, *states: str) -> int:
        return sum(1 for s in self.states.values() if s in states)


def sweep_command(
    spec_path: str | Path,
    *,
    out: str | Path | None = None,
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    threads: int = 1,
    only: str | None = None,
    dry_run: bool = False,
    stream: TextIO | None = None,
) -> int:
    """The ``reedrl sweep`` command; returns its exit code (errors in the spec raise ConfigError).

    Output (default: stdout) gets the live summary, each run's start and end, and the final
    summary with every failed run's error line.
    """
    stream = stream if stream is not None else sys.stdout
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; valid choices: {', '.join(BACKENDS)}")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be positive, got {workers}")
    spec = SweepSpec.load(spec_path)
    root = sweep_out(spec, out)
    runs = expand(spec, root, threads)
    if only is not None:
        selected = [run for run in runs if only in run.name]
        if not selected:
            names = ", ".join(run.name for run in runs[:5]) + (", ..." if len(runs) > 5 else "")
            raise ConfigError(f"--only {only!r} matches none of the {len(runs)} runs ({names})")
        runs = selected
    states = {run.name: run_state(run) for run in runs}  # refuses foreign/different directories
    estimate = describe_estimate(estimate_compute(runs, states), _slots(backend, workers, threads))
    if dry_run:
        _list_runs(spec, root, runs, states, stream)
        if estimate is not None:
            stream.write(estimate + "\n")
        return 0
    try:
        (root / LOG_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent that is a file, read-only, ...: before any run starts
        where = "--out" if out is not None else "out (the spec's)"
        raise RunDirectoryError(f"{where} {root}: cannot create the sweep folder there ({exc.strerror or exc})") from None
    runner = make_backend(backend, workers, threads, address)
    stream.write(
        f"sweep {spec.name}: {len(runs)} runs in {root} ({_state_counts(states)}); {runner.describe()}\n"
        f"logs: {root / LOG_DIR}\n" + (f"{estimate}\n" if estimate is not None else "")
    )
    stream.flush()
    display = LiveSummary(spec.name, len(runs), stream)
    result = run_sweep(runs, states, root, runner, threads, display)
    display.close()
    _report(spec, root, result, stream)
    if result.interrupted is not None:
        return 128 + result.interrupted
    return EXIT_FAILED if result.count("failed") else 0


def run_sweep(
    runs: list[SweepRun], states: dict[str, str], root: Path, backend: Backend, threads: int, display: LiveSummary
) -> SweepResult:
    """Execute ``runs`` (``states`` from :func:`run_state`) on ``backend``; closes the backend."""
    result = SweepResult(total=len(runs))
    for run in runs:
        if states[run.name] == "done":
            result.states[run.name] = "skipped"
    pending = [run for run in runs if run.name not in result.states]
    selected = {run.name for run in runs}
    running: dict[concurrent.futures.Future[RunOutcome], SweepRun] = {}

    def refresh() -> None:
        display.update(result.count("finished", "skipped"), len(running), result.count("failed"), len(pending))

    restore = _handle_signals()
    try:
        while pending or running:
            for run in list(pending):
                if len(running) >= backend.slots:
                    break
                blocker = _dependency(run, result, selected, root)
                if blocker == "wait":
                    continue
                pending.remove(run)
                if blocker is not None:
                    result.states[run.name], result.errors[run.name] = "failed", blocker
                    display.event(f"FAILED {run.name}: {blocker}")
                    continue
                resume = states[run.name] == "resumable"
                job = RunJob(run.name, str(run.directory), str(log_path(root, run)), run.train_args, threads)
                running[backend.submit(job)] = run
                display.event(f"started {run.name}" + (" (resume)" if resume else ""))
            refresh()
            if not running:
                break  # every pending run waits for a source that can no longer finish (cannot happen)
            finished, _ = concurrent.futures.wait(running, timeout=POLL_S, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in finished:
                run = running.pop(future)
                _record(run, _outcome(run, future), result, display)
            refresh()
    except KeyboardInterrupt as exc:
        result.interrupted = exc.signum if isinstance(exc, _Interrupted) else signal.SIGINT
        display.event(f"interrupted: stopping {len(running)} running run{'' if len(running) == 1 else 's'} (the same command resumes them)")
        backend.close(terminate=True)
        for run in running.values():
            result.states.setdefault(run.name, "stopped")
        return result
    finally:
        restore()
    backend.close(terminate=False)
    return result


def _dependency(run: SweepRun, result: SweepResult, selected: set[str], root: Path) -> str | None:
    """None: ready; "wait": its reward source is still to finish; else why it cannot run."""
    source = run.depends_on
    if source is None:
        return None
    state = result.states.get(source)
    if state in ("finished", "skipped"):
        return None
    if state is not None:
        return f"reward source {source} {state}"
    if source in selected:
        return "wait"
    if (root / source / SUMMARY_FILE).is_file():
        return None
    return f"reward source {source} has not finished (and is not selected by --only)"


def _outcome(run: SweepRun, future: concurrent.futures.Future[RunOutcome]) -> RunOutcome:
    try:
        return future.result()
    except Exception as exc:  # a backend failure (e.g. a Ray worker lost) fails this run only
        lines = str(exc).strip().splitlines() or [type(exc).__name__]
        return RunOutcome(run.name, "failed", error=f"{type(exc).__name__}: {lines[-1]}")


def _record(run: SweepRun, outcome: RunOutcome, result: SweepResult, display: LiveSummary) -> None:
    result.states[run.name] = outcome.state
    if outcome.resumed:
        result.resumed.add(run.name)
    if outcome.state == "finished":
        display.event(f"finished {run.name} ({outcome.seconds:.0f} s)")
    elif outcome.state == "skipped":
        display.event(f"skipped {run.name} (finished meanwhile)")
    elif outcome.state == "failed":
        result.errors[run.name] = outcome.error or "failed"
        display.event(f"FAILED {run.name}: {result.errors[run.name]}")


def _handle_signals() -> Callable[[], None]:
    """SIGTERM and SIGHUP stop the sweep like Ctrl-C; returns the function restoring the old handlers."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum: int, frame: object) -> None:
        raise _Interrupted(signum)

    names = ("SIGTERM", "SIGHUP")
    previous = {name: signal.signal(getattr(signal, name), handler) for name in names if hasattr(signal, name)}

    def restore() -> None:
        for name, old in previous.items():
            signal.signal(getattr(signal, name), old)

    return restore


def _slots(backend: str, workers: int | None, threads: int) -> int | None:
    """Runs at a time: the local backend's count (None for Ray without ``--workers``: the
    cluster decides)."""
    return local_workers(workers, threads) if backend == "local" or workers is not None else None


def _state_counts(states: dict[str, str]) -> str:
    return ", ".join(f"{sum(1 for s in states.values() if s == state)} {state}" for state in ("done", "resumable", "new"))


def _list_runs(spec: SweepSpec, root: Path, runs: list[SweepRun], states: dict[str, str], stream: TextIO) -> None:
    stream.write(f"sweep {spec.name}: {len(runs)} runs in {root} ({_state_counts(states)})\n")
    for run in runs:
        state = states[run.name]
        if state != "done" and log_locked(log_path(root, run)):
            state = "running"  # by another process now
        args = run.resume_args if states[run.name] == "resumable" else run.train_args
        after = f"  (after {run.depends_on})" if run.depends_on else ""
        stream.write(f"{state:<10} {run.name}{after}\n{'':<10} {shlex.join(python_command(args))}\n")


def _report(spec: SweepSpec, root: Path, result: SweepResult, stream: TextIO) -> None:
    done = result.count("finished", "skipped")
    parts = [f"{done} done ({result.count('skipped')} already finished, {len(result.resumed)} resumed)"]
    parts.append(f"{result.count('failed')} failed")
    if result.count("stopped"):
        parts.append(f"{result.count('stopped')} stopped")
    pending = result.total - len(result.states)
    lines = [f"sweep {spec.name}: " + ", ".join(parts) + (f", {pending} not started" if pending > 0 else "")]
    failed = [name for name, state in result.states.items() if state == "failed"]
    if failed:
        lines.append("failed runs:")
        for name in failed:
            lines.append(f"  {name}: {result.errors.get(name, 'failed')}")
            log = root / LOG_DIR / f"{name}.log"
            if log.is_file():
                lines.append(f"    log: {log}")
    lines.append(f"results: {root}")
    stream.write("\n".join(lines) + "\n")
    stream.flush()
