"""Deprecated since 0.2: ``reedrl.experiments`` was split into three packages, one concept each:

- :mod:`reedrl.runs`: a run (its config and presets, run directory and file names, logging,
  reward reuse, building and training it);
- :mod:`reedrl.sweeps`: grids of runs, local or on Ray;
- :mod:`reedrl.reports`: tables, statistics and figures over finished runs.

The old module paths still import (``import reedrl.experiments.presets`` is
``reedrl.runs.presets``, the same module object), with a :class:`DeprecationWarning`, so scripts
and checkpoints that name them keep working for one more release.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings
from types import ModuleType

MOVED: dict[str, str] = {
    "config": "reedrl.runs.config",
    "presets": "reedrl.runs.presets",
    "rundir": "reedrl.runs.rundir",
    "logger": "reedrl.runs.logger",
    "reward_reuse": "reedrl.runs.reward_reuse",
    "run": "reedrl.runs.train",
    "sweep": "reedrl.sweeps.spec",
    "sweep_backends": "reedrl.sweeps.backends",
    "sweep_runner": "reedrl.sweeps.runner",
    "report": "reedrl.reports.report",
    "report_figures": "reedrl.reports.figures",
    "report_render": "reedrl.reports.render",
    "report_stats": "reedrl.reports.stats",
}
"""Old submodule name -> its module now."""


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Imports ``reedrl.experiments.X`` as the module :data:`MOVED` names."""

    def find_spec(self, fullname: str, path: object = None, target: object = None) -> importlib.machinery.ModuleSpec | None:
        prefix, _, name = fullname.rpartition(".")
        if prefix != __name__ or name not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        new = MOVED[spec.name.rpartition(".")[2]]
        warnings.warn(f"{spec.name} moved to {new} (reedrl 0.2); import it from there", DeprecationWarning, stacklevel=2)
        return importlib.import_module(new)

    def exec_module(self, module: ModuleType) -> None:
        pass  # already executed under its new name


if not any(isinstance(finder, _MovedModules) for finder in sys.meta_path):
    sys.meta_path.insert(0, _MovedModules())


def __getattr__(name: str) -> ModuleType:
    if name in MOVED:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
