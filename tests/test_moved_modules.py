"""``reedrl.experiments`` was split into ``reedrl.runs``, ``reedrl.sweeps`` and
``reedrl.reports`` (issue 27, item 5); its old module paths still import, as the same modules,
with a DeprecationWarning naming the new path."""

import importlib
import subprocess
import sys

import pytest

from reedrl.experiments import MOVED
from tests.conftest import cli_env


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_module_path_is_the_moved_module_with_a_warning(old):
    code = (f"import warnings; warnings.simplefilter('error')\n"
            f"try:\n    import reedrl.experiments.{old}\nexcept DeprecationWarning as w:\n    print(w)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=cli_env(), timeout=120)
    assert done.stdout.strip() == (f"reedrl.experiments.{old} moved to {MOVED[old]} (reedrl 0.2); "
                                   "import it from there"), done.stderr[-2000:]
    with pytest.warns(DeprecationWarning):
        module = importlib.import_module(f"reedrl.experiments.{old}") if f"reedrl.experiments.{old}" not in sys.modules \
            else _reimport(old)
    assert module is importlib.import_module(MOVED[old])


def _reimport(old):
    del sys.modules[f"reedrl.experiments.{old}"]
    return importlib.import_module(f"reedrl.experiments.{old}")


def test_no_module_of_reedrl_imports_the_old_paths():
    found = subprocess.run(["git", "grep", "-l", "reedrl\\.experiments\\.", "--", "src", "benchmarks", "scripts"],
                           capture_output=True, text=True, cwd=cli_env()["PYTHONPATH"].split(":")[0] + "/..")
    assert [path for path in found.stdout.split() if path != "src/reedrl/experiments/__init__.py"] == []
