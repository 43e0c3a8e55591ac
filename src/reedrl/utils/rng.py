"""Explicit randomness. Seeds are derived from the run seed at the entry point only."""

from __future__ import annotations

import numpy as np
import torch


def derive_seed(seed: int, *keys: int | str) -> int:
    """A 32-bit seed that depends only on ``seed`` and the ``keys`` (e.g. ``"env", episode``)."""
    words = [seed] + [k if isinstance(k, int) else int.from_bytes(k.encode()[:8].ljust(8, b"\0"), "little") for k in keys]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def numpy_generator(seed: int, *keys: int | str) -> np.random.Generator:
    """A numpy Generator for one component, independent of every other component's stream."""
    return np.random.default_rng(derive_seed(seed, *keys))


def torch_generator(seed: int, *keys: int | str, device: torch.device | str = "cpu") -> torch.Generator:
    """A torch Generator on ``device`` seeded from ``seed`` and ``keys``."""
    generator = torch.Generator(device=device)
    generator.manual_seed(derive_seed(seed, *keys))
    return generator


def require_generator(rng: object, owner: str) -> np.random.Generator:
    """Fail fast when a component is built without an explicit numpy Generator."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"{owner} needs an explicit numpy.random.Generator, got {type(rng).__name__}")
    return rng
