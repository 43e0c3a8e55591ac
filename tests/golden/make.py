"""``python -m tests.golden.make [CASE ...]``: run the golden cases and write their canonical
run-directory files to ``tests/golden/expected/CASE.json`` (see ``cases.py``).

The committed files are what the code of the commit that last wrote them produced on the CPU
it ran on. The kernels are pinned (``cases.PINNED_ENV``), yet another CPU model can still sum in
another order (seen here: goldens made on an AMD EPYC, compared on an Intel Xeon, differ in the
7th digit of a return from SAC's first updates on). So where the committed files are not
reproduced, :func:`expected_files` runs that commit's own code (``git archive``) on this machine
and the new code must reproduce *that*, file for file: the claim is "behaviour unchanged since
the golden commit", which only a comparison on one machine can test.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

from tests.conftest import cli_env
from tests.golden.cases import CASES, HUMAN_CASES, pinned_env
from tests.run_files import canonical_files

GOLDEN_DIR = Path(__file__).resolve().parent / "expected"
ROOT = GOLDEN_DIR.parents[2]


def run_case(name: str, out: Path, src: Path | None = None) -> dict[str, str]:
    """Run golden case ``name`` under ``out`` and return its canonical files; ``src``: the
    ``src/`` folder of the code to run (default: this checkout's)."""
    env = pinned_env(cli_env())
    if src is not None:
        env["PYTHONPATH"] = str(src) + os.pathsep + env["PYTHONPATH"]
    args = [sys.executable, "-m", "reedrl", *CASES[name], "--no-progress", "--out", str(out), "--name", name]
    if name in HUMAN_CASES:
        return _run_human_case(name, args, env, out)
    result = subprocess.run(args, capture_output=True, text=True, env=env, timeout=900, cwd=out)
    if result.returncode != 0:
        raise RuntimeError(f"golden case {name} failed: {result.stderr[-2000:]}")
    return canonical_files(out / name)


def _run_human_case(name: str, args: list[str], env: dict[str, str], out: Path) -> dict[str, str]:
    """A human-teacher case: the trainer serves its queries and a script answers them over
    HTTP as the oracle would (``tests.human.helpers``); then the run's files, ``human/`` as its
    answers."""
    from reedrl.human.server import free_port
    from tests.human.helpers import label_over_http, wait_for_store, wait_healthy

    port = free_port()
    trainer = subprocess.Popen([*args, "--set", f"human.port={port}"], env=env, cwd=out, text=True,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        store = wait_for_store(out / name, 1, trainer)
        wait_healthy(f"http://127.0.0.1:{port}", trainer)
        label_over_http(port, store, HUMAN_CASES[name], trainer)
        _, err = trainer.communicate(timeout=900)
        if trainer.returncode != 0:
            raise RuntimeError(f"golden case {name} failed: {err[-2000:]}")
        rows = [store.query_row(i) for i in range(1, HUMAN_CASES[name] + 1)]
        answers = [(row["session"], row["idx"], row["swapped"], *answer) for row in rows
                   for answer in store._read("SELECT choice, labeller FROM answer WHERE query = ? ORDER BY id", (row["id"],))]
        store.close()
    finally:
        if trainer.poll() is None:
            os.killpg(trainer.pid, signal.SIGKILL)
    files = {key: value for key, value in canonical_files(out / name).items() if not key.startswith("human/")}
    files["human/answers"] = json.dumps([list(answer) for answer in answers])
    config = json.loads(files["config.json"])
    config["config"]["human"]["port"] = "free"  # a free port, another each time
    files["config.json"] = json.dumps(config, indent=1, sort_keys=True)
    return files


def committed_files(name: str) -> dict[str, str]:
    return json.loads((GOLDEN_DIR / f"{name}.json").read_text())


MACHINE_FREE = ("config.json",)
"""Golden files no CPU's arithmetic enters (the resolved settings): always compared with the
committed files, and patched by hand when a setting is added (every run's config.json gains it)."""


def golden_commit(name: str) -> str | None:
    """The commit that last wrote case ``name``'s results (a change to more than its
    :data:`MACHINE_FREE` files: a commit that only added a setting to every config.json is passed
    over, so the code of that commit is not compared with itself); None outside a git checkout."""
    path = GOLDEN_DIR / f"{name}.json"
    try:
        result = subprocess.run(["git", "log", "--format=%H", "--", str(path)], cwd=ROOT,
                                capture_output=True, text=True, timeout=60)
    except OSError:
        return None
    if result.returncode != 0:
        return None
    for commit in result.stdout.split():
        if _results_at(commit, path) != _results_at(f"{commit}^", path):
            return commit
    return None


def _results_at(revision: str, path: Path) -> dict[str, str] | None:
    """A golden file at ``revision`` less its machine-free entries (None where it did not exist)."""
    shown = subprocess.run(["git", "show", f"{revision}:{path.relative_to(ROOT).as_posix()}"], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
    if shown.returncode != 0:
        return None
    return {key: value for key, value in json.loads(shown.stdout).items() if key not in MACHINE_FREE}


def files_at_commit(commit: str, name: str, work: Path) -> dict[str, str]:
    """Case ``name`` run by ``commit``'s own ``src/`` (extracted under ``work``) on this machine."""
    tree = work / commit[:12]
    if not (tree / "src").is_dir():
        tree.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "archive", commit, "src"], cwd=ROOT, capture_output=True, check=True, timeout=120)
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True, timeout=120)
    out = work / f"{name}-at-{commit[:12]}"
    out.mkdir()
    return run_case(name, out, src=tree / "src")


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
