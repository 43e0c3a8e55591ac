"""What machine a process runs on: the CPU model, cores and torch threads beside the software.

Run times and speed figures move with the CPU (the project's machines alternate between AVX2
and AVX-512 kinds), so every recorded time names its machine: the run directory's
``sittings.jsonl`` and ``summary.json``, and the benchmarks' JSON.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any

import numpy as np
import torch


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; ``platform.processor()`` where there is none)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def describe_machine() -> dict[str, Any]:
    """CPU model, logical cores, torch's current intra-op threads, platform, Python, torch and
    numpy versions, and the CUDA device's name (None without one)."""
    return {
        "cpu": cpu_model(),
        "logical_cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
    }


def physical_memory_bytes() -> int | None:
    """This machine's RAM in bytes (POSIX ``sysconf``), None where it cannot be read."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):  # pragma: no cover - e.g. Windows
        return None
