"""reedrl: sample-efficient preference-based reinforcement learning (PEBBLE, REED, ...)."""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["make_env", "__version__"]


def __getattr__(name: str) -> Any:
    # Lazy so that `import reedrl.data...` does not load the simulators.
    if name == "make_env":
        from reedrl.envs import make_env

        return make_env
    raise AttributeError(f"module 'reedrl' has no attribute {name!r}")
