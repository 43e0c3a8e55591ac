"""Temporarily changing torch's intra-op thread count."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch


@contextlib.contextmanager
def torch_threads(count: int) -> Iterator[None]:
    """Run the block with ``count`` torch threads, then restore the previous count.

    Used where a loop alternates tiny tensor work with work in other processes: after each
    parallel region, torch's idle OpenMP threads spin-wait for a while, and on a 2-core machine
    that spinning takes a core from the env worker processes (a PPO rollout over sharded envs
    ran ~13% faster with one torch thread than with two).
    """
    if count < 1:
        raise ValueError(f"torch_threads: count must be >= 1, got {count}")
    before = torch.get_num_threads()
    if before == count:
        yield
        return
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(before)
