"""``python -m tests.golden.make [CASE ...]``: run the golden cases and write their canonical
run-directory files to ``tests/golden/expected/CASE.json`` (see ``cases.py``)."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from tests.conftest import cli_env
from tests.golden.cases import CASES, pinned_env
from tests.run_files import canonical_files

GOLDEN_DIR = Path(__file__).resolve().parent / "expected"


def run_case(name: str, out: Path) -> dict[str, str]:
    """Run golden case ``name`` under ``out`` and return its canonical files."""
    result = subprocess.run([sys.executable, "-m", "reedrl", *CASES[name], "--no-progress", "--out", str(out), "--name", name],
                            capture_output=True, text=True, env=pinned_env(cli_env()), timeout=900)
    if result.returncode != 0:
        raise RuntimeError(f"golden case {name} failed: {result.stderr[-2000:]}")
    return canonical_files(out / name)


def main(names: list[str]) -> int:
    GOLDEN_DIR.mkdir(exist_ok=True)
    for name in names or list(CASES):
        with tempfile.TemporaryDirectory() as out:
            files = run_case(name, Path(out))
        (GOLDEN_DIR / f"{name}.json").write_text(json.dumps(files, indent=1, sort_keys=True) + "\n")
        print(f"{name}: {len(files)} files")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
