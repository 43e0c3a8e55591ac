"""reedrl: sample-efficient preference-based reinforcement learning (PEBBLE, REED, ...).

The Python API (:mod:`reedrl.api`): ``reedrl.train(task, ...) -> Run``, ``reedrl.resume``,
``reedrl.load_reward(run_dir)``, ``reedrl.wrappers.LearnedReward``, ``reedrl.make_env``;
``reedrl.register`` adds a method to the registry (:mod:`reedrl.registry`).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"
__all__ = ["Run", "__version__", "configure", "load_reward", "make_env", "register", "resume", "train", "wrappers"]

# Lazy, so that `import reedrl.data...` loads neither torch's models nor the simulators.
_API = {"Run", "configure", "load_reward", "resume", "train"}


def __getattr__(name: str) -> Any:
    if name == "make_env":
        from reedrl.envs import make_env

        return make_env
    if name in _API:
        return getattr(importlib.import_module("reedrl.api"), name)
    if name == "register":
        from reedrl.registry import register

        return register
    if name == "wrappers":
        return importlib.import_module("reedrl.wrappers")
    raise AttributeError(f"module 'reedrl' has no attribute {name!r}")
