"""The layers of ``src/reedrl``, read from the source with ``ast`` (nothing is imported).

The bottom and middle layers (data, teachers, queries, rewards, agents, reed, algorithms) know
nothing of how a run is configured, started or shown: no module of theirs imports
``reedrl.runs``, ``reedrl.sweeps``, ``reedrl.reports``, ``reedrl.experiments`` (their
deprecated old name), ``reedrl.human`` or ``reedrl.interfaces``, at the top or inside a
function. And no two modules anywhere import each other (issue 27): such a pair is one concept
split in two, or needs a third module both use.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

SOURCE = Path(__file__).resolve().parents[1] / "src"
LOWER_LAYERS = ("algorithms", "agents", "rewards", "reed", "data", "queries", "teachers")
UPPER_LAYERS = ("reedrl.runs", "reedrl.sweeps", "reedrl.reports", "reedrl.experiments", "reedrl.human", "reedrl.interfaces")


@cache
def modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module of the package (a package is its ``__init__``)."""
    found = {}
    for path in sorted((SOURCE / "reedrl").rglob("*.py")):
        parts = list(path.relative_to(SOURCE).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


def imported_modules(name: str) -> set[str]:
    """The ``reedrl`` modules module ``name`` imports (:func:`imports_in` of its file)."""
    path = modules()[name]
    return imports_in(path.read_text(), name, path.name == "__init__.py", set(modules()))


def imports_in(text: str, name: str, is_package: bool, known: set[str]) -> set[str]:
    """The ``reedrl`` modules the source ``text`` of module ``name`` names in any import
    statement, wherever it stands (top level, a function, ``if TYPE_CHECKING``).
    ``from package import x`` counts as an import of the submodule ``package.x`` when that is
    one of the ``known`` modules, else of ``package``; relative imports are resolved against
    ``name``'s package (``name`` itself when ``is_package``)."""
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = parts[: len(parts) - node.level + 1]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                assert node.module is not None
                source = node.module
            for alias in node.names:
                submodule = f"{source}.{alias.name}"
                found.add(submodule if submodule in known else source)
    return {module for module in found if module == "reedrl" or module.startswith("reedrl.")}


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def test_the_scan_sees_every_import_form() -> None:
    """Absolute and relative, top-level and in functions, ``import x`` and ``from x import y``."""
    text = (
        "import numpy\n"
        "import reedrl.data.replay\n"
        "from reedrl.rewards import RewardEnsemble\n"
        "from reedrl.envs import toy\n"
        "from . import hooks\n"
        "from ..teachers.base import Teacher\n"
        "def later():\n"
        "    from reedrl.human.config import HUMAN_TEACHER\n"
        "    import reedrl.interfaces\n"
        "if True:\n"
        "    from .config import PebbleConfig\n"
    )
    known = {"reedrl.envs", "reedrl.envs.toy", "reedrl.algorithms.hooks", "reedrl.rewards"}
    assert imports_in(text, "reedrl.algorithms.session", False, known) == {
        "reedrl.data.replay", "reedrl.rewards", "reedrl.envs.toy", "reedrl.algorithms.hooks",
        "reedrl.teachers.base", "reedrl.human.config", "reedrl.interfaces", "reedrl.algorithms.config",
    }
    # In a package's __init__, "." is the package itself.
    assert imports_in("from .surf import X\n", "reedrl.rewards.trainers", True, set()) == {"reedrl.rewards.trainers.surf"}


def _lower_modules() -> list[str]:
    return [name for name in modules() if any(_in(name, f"reedrl.{layer}") for layer in LOWER_LAYERS)]


@pytest.mark.parametrize("name", _lower_modules())
def test_lower_layers_do_not_import_experiments_human_or_interfaces(name: str) -> None:
    upward = sorted(m for m in imported_modules(name) if any(_in(m, layer) for layer in UPPER_LAYERS))
    assert not upward, f"{name} imports {', '.join(upward)}: pass what it needs in from the caller instead"


def test_no_two_modules_import_each_other() -> None:
    graph = {name: imported_modules(name) for name in modules()}
    circles = sorted(
        f"{a} <-> {b}" for a, targets in graph.items() for b in targets if a < b and a in graph.get(b, ())
    )
    assert not circles, "two-module import circles: " + "; ".join(circles)
