"""The running time of a training loop, continued across resumes."""

from __future__ import annotations

import time


class LoopClock:
    """Wall-clock and process CPU seconds a loop has run, starting from the counts its
    checkpoint holds (0 for a new run).

    Wall time counts everything, including the time the process was stopped (SIGSTOP, as a
    paused sweep is) or waited for a core; CPU time (``time.process_time``: all of the process's
    threads) counts neither, so with one torch thread it is the run's time on a core of its own.
    A ``cpu_time`` of NaN (a checkpoint written before CPU time was recorded) stays NaN.
    """

    def __init__(self, wall_time: float, cpu_time: float) -> None:
        self._wall_start = time.perf_counter() - wall_time
        self._cpu_start = time.process_time() - cpu_time

    def read(self) -> tuple[float, float]:
        """(wall seconds, CPU seconds) so far."""
        return time.perf_counter() - self._wall_start, time.process_time() - self._cpu_start
