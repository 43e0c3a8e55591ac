"""Where sweep runs execute: a local pool of subprocesses, or Ray tasks.

Both backends run the same function, :func:`execute_run`, which runs one
``python -m reedrl train ...`` subprocess (or ``train --resume RUN_DIR``) with its output
appended to the run's log. The log is locked (``flock``) for as long as the run's process
lives, so two sweeps over the same folder never train one run twice: the second waits for the
first and then finds the run finished. Whether a run is new, resumed or already done is decided
under that lock, from the run directory:

- ``summary.json`` exists: finished, skipped;
- ``config.json`` exists: ``train --resume`` (from the last checkpoint; a run killed before its
  first checkpoint restarts from step 0 but keeps the labels in its preference log; a resumed
  run keeps the ``threads`` of its config);
- otherwise: ``train`` creates the directory (an empty folder left by a kill inside the
  directory creation is removed first).

``LocalBackend`` runs ``workers`` subprocesses at a time (threads wait on them). ``RayBackend``
submits one Ray task per run (``num_cpus=threads``), to an existing cluster (``address``; every
node needs reedrl installed and the sweep folder on a shared filesystem) or to a local Ray
instance it starts and stops.
"""

from __future__ import annotations

import concurrent.futures
import fcntl
import logging
import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Protocol

from reedrl.errors import ConfigError
from reedrl.runs.rundir import CONFIG_FILE
from reedrl.sweeps.spec import SUMMARY_FILE

BACKENDS = ("local", "ray")
LOCK_POLL_S = 0.5
TERMINATE_GRACE_S = 10.0
ERROR_PREFIX = "reedrl: error:"
HEADER = "=== reedrl sweep"


@dataclass(frozen=True)
class RunJob:
    """What a backend needs to execute one run (plain values: it travels to Ray workers)."""

    name: str
    directory: str
    log: str
    train_args: tuple[str, ...]
    """``python -m reedrl`` arguments that start the run."""
    threads: int

    @property
    def resume_args(self) -> tuple[str, ...]:
        return ("train", "--resume", self.directory, "--no-progress")


@dataclass(frozen=True)
class RunOutcome:
    """How one execution ended. ``state``: finished, skipped (already done), failed, stopped."""

    name: str
    state: str
    error: str | None = None
    """The failure's last error line (``reedrl: error: ...`` or the traceback's last line)."""
    resumed: bool = False
    seconds: float = 0.0


class Backend(Protocol):
    """Runs jobs concurrently, at most ``slots`` at a time (the caller keeps to that)."""

    slots: int

    def describe(self) -> str:
        """Where the runs go, for the sweep's first line."""

    def submit(self, job: RunJob) -> concurrent.futures.Future[RunOutcome]: ...

    def close(self, terminate: bool) -> None:
        """Release the workers; ``terminate``: stop running jobs first (they resume next time)."""


def execute_run(job: RunJob, stop: threading.Event | None = None, processes: _ProcessSet | None = None) -> RunOutcome:
    """Run (or resume, or skip) one run as a subprocess; never raises for a failing run.

    ``stop`` (set by the caller) abandons waiting for the log lock and marks a terminated run
    ``stopped``; ``processes`` tracks the subprocess so the caller can terminate it.
    """
    start = time.monotonic()
    log = Path(job.log)
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as handle:
        if not _lock(handle, stop):
            return RunOutcome(job.name, "stopped")
        directory = Path(job.directory)
        if (directory / SUMMARY_FILE).is_file():
            return RunOutcome(job.name, "skipped")
        resumed = (directory / CONFIG_FILE).is_file()
        if not resumed and directory.exists():
            if any(p.name != f".{CONFIG_FILE}.tmp" for p in directory.iterdir()):
                return RunOutcome(job.name, "failed", f"{directory} exists but is not a reedrl run directory")
            shutil.rmtree(directory)  # a kill inside RunDirectory.create: nothing was trained
        command = [sys.executable, "-m", "reedrl", *(job.resume_args if resumed else job.train_args)]
        handle.write(f"{HEADER} {time.strftime('%Y-%m-%d %H:%M:%S')}: {shlex.join(command)}\n".encode())
        handle.flush()
        offset = handle.tell()
        env = dict(os.environ)
        # Each run gets its share of the machine: BLAS/OpenMP pools sized like torch's threads.
        env.update(OMP_NUM_THREADS=str(job.threads), MKL_NUM_THREADS=str(job.threads), PYTHONUNBUFFERED="1")
        # The child shares the log's open file (and so its lock) until it exits.
        process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=handle, stderr=subprocess.STDOUT, env=env)
        if processes is not None:
            processes.add(process)
        try:
            returncode = _wait(process)
        except BaseException:  # KeyboardInterrupt (a Ray cancel): stop the child before leaving
            _terminate(process)
            raise
        finally:
            if processes is not None:
                processes.discard(process)
    seconds = time.monotonic() - start
    if returncode == 0 and (directory / SUMMARY_FILE).is_file():
        return RunOutcome(job.name, "finished", resumed=resumed, seconds=seconds)
    if stop is not None and stop.is_set():
        return RunOutcome(job.name, "stopped", resumed=resumed, seconds=seconds)
    error = last_error_line(_read_from(log, offset)) or _describe_exit(returncode)
    return RunOutcome(job.name, "failed", error=error, resumed=resumed, seconds=seconds)


def last_error_line(text: str) -> str | None:
    """The line that says why a run failed: the last ``reedrl: error:`` line, else the exception
    line of the last traceback, else None."""
    lines = text.splitlines()
    for line in reversed(lines):
        if line.startswith(ERROR_PREFIX):
            return line.strip()
    starts = [i for i, line in enumerate(lines) if line.startswith("Traceback (most recent call last)")]
    if starts:
        # The frames are indented; the first unindented line after them is the exception.
        for line in lines[starts[-1] + 1 :]:
            if line.strip() and not line.startswith((" ", "\t")):
                return line.strip()
    return None


def _describe_exit(returncode: int) -> str:
    if returncode < 0:
        try:
            return f"killed by signal {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    if returncode == 0:
        return f"exited with code 0 but wrote no {SUMMARY_FILE}"
    return f"exited with code {returncode}"


def _read_from(path: Path, offset: int, limit: int = 200_000) -> str:
    with open(path, "rb") as f:
        f.seek(offset)
        data = f.read()
    return data[-limit:].decode(errors="replace")


def log_locked(path: Path) -> bool:
    """Whether another process holds ``path``'s lock (a run of it is executing now)."""
    if not path.is_file():
        return False
    with open(path, "ab") as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
    return False


def _lock(handle: IO[bytes], stop: threading.Event | None) -> bool:
    """Take the log's exclusive lock, waiting while another process runs this run."""
    while True:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if stop is not None and stop.wait(LOCK_POLL_S):
                return False
            if stop is None:
                time.sleep(LOCK_POLL_S)


def _wait(process: subprocess.Popen) -> int:
    """``process.wait()`` in short slices: Ray delivers a cancel as an exception between Python
    bytecodes, which a single blocking wait would hold off until the run ends."""
    while True:
        try:
            return process.wait(timeout=LOCK_POLL_S)
        except subprocess.TimeoutExpired:
            continue


def _terminate(process: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL after a grace period (the run resumes from its checkpoint)."""
    if process.poll() is not None:
        return
    process.terminate()
    try:
        process.wait(TERMINATE_GRACE_S)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


class _ProcessSet:
    """The subprocesses running now, for termination from another thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._processes: set[subprocess.Popen] = set()

    def add(self, process: subprocess.Popen) -> None:
        with self._lock:
            self._processes.add(process)

    def discard(self, process: subprocess.Popen) -> None:
        with self._lock:
            self._processes.discard(process)

    def terminate_all(self) -> None:
        with self._lock:
            processes = list(self._processes)
        for process in processes:
            if process.poll() is None:
                process.terminate()
        deadline = time.monotonic() + TERMINATE_GRACE_S
        for process in processes:
            try:
                process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def machine_cores() -> int:
    """CPU cores this process may use (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def local_workers(workers: int | None, threads: int) -> int:
    """Runs at a time on this machine: ``workers``, else cores // threads (at least 1)."""
    return workers if workers is not None else max(1, machine_cores() // threads)


class LocalBackend:
    """``workers`` concurrent subprocesses on this machine (default: :func:`local_workers`)."""

    def __init__(self, workers: int | None = None, threads: int = 1) -> None:
        self.slots = local_workers(workers, threads)
        if self.slots < 1:
            raise ConfigError(f"--workers must be positive, got {self.slots}")
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=self.slots, thread_name_prefix="reedrl-sweep")
        self._stop = threading.Event()
        self._processes = _ProcessSet()

    def describe(self) -> str:
        return f"local, {self.slots} worker{'' if self.slots == 1 else 's'}"

    def submit(self, job: RunJob) -> concurrent.futures.Future[RunOutcome]:
        return self._pool.submit(execute_run, job, self._stop, self._processes)

    def close(self, terminate: bool) -> None:
        if terminate:
            self._stop.set()
            self._processes.terminate_all()
        self._pool.shutdown(wait=True, cancel_futures=True)


def import_ray():
    """``ray``, or a ConfigError saying how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--backend ray needs Ray: pip install 'reedrl[ray]' (or pip install ray); "
            "valid backends: " + ", ".join(BACKENDS)
        ) from None
    return ray


class RayBackend:
    """One Ray task per run (``num_cpus=threads``) on a cluster (``address``) or a local instance.

    A local instance gets ``workers * threads`` CPUs (default: all cores). ``slots`` (the runs
    in flight) is ``workers``, else the cluster's CPUs // threads.
    """

    def __init__(self, address: str | None = None, workers: int | None = None, threads: int = 1) -> None:
        ray = import_ray()
        if workers is not None and workers < 1:
            raise ConfigError(f"--workers must be positive, got {workers}")
        self._ray = ray
        self._address = address
        options = {"logging_level": logging.WARNING, "log_to_driver": False}
        if address:
            ray.init(address=address, **options)
        else:
            num_cpus = workers * threads if workers is not None else machine_cores()
            # Workers of a local instance import reedrl from where this process does.
            package_root = str(Path(__file__).resolve().parents[2])
            path = os.pathsep.join(p for p in (package_root, os.environ.get("PYTHONPATH")) if p)
            ray.init(
                num_cpus=num_cpus, include_dashboard=False, runtime_env={"env_vars": {"PYTHONPATH": path}}, **options
            )
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.slots = workers if workers is not None else max(1, cpus // threads)
        self._remote = ray.remote(num_cpus=threads, max_retries=0)(execute_run)
        self._refs: list = []

    def describe(self) -> str:
        where = self._address or "a local Ray instance"
        return f"ray ({where}), {self.slots} runs at a time"

    def submit(self, job: RunJob) -> concurrent.futures.Future[RunOutcome]:
        ref = self._remote.remote(job)
        self._refs.append(ref)
        return ref.future()

    def close(self, terminate: bool) -> None:
        ray = self._ray
        if terminate:
            _, pending = ray.wait(self._refs, num_returns=len(self._refs), timeout=0)
            for ref in pending:
                # Not forced: the task gets KeyboardInterrupt and terminates its subprocess.
                ray.cancel(ref, force=False)
            if pending:
                ray.wait(pending, num_returns=len(pending), timeout=TERMINATE_GRACE_S + 5)
        ray.shutdown()


def make_backend(name: str, workers: int | None, threads: int, address: str | None = None) -> Backend:
    """``local`` or ``ray`` (``address``: an existing Ray cluster; only for ray)."""
    if name == "local":
        if address:
            raise ConfigError("--address is for --backend ray")
        return LocalBackend(workers, threads)
    if name == "ray":
        return RayBackend(address, workers, threads)
    raise ConfigError(f"unknown backend {name!r}; valid choices: {', '.join(BACKENDS)}")
