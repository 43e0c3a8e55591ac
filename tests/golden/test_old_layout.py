"""Run directories of the old layout resume (issue 27): a run started by the code of the golden
commit (before the preference-learner refactor, the package split and ``env_kwargs``), killed
right after a checkpoint, is resumed by this code and ends as a run of this code does, file for
file (timing aside), ``config.json`` excepted (it keeps the old code's fields)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.conftest import cli_env
from tests.golden.cases import CASES, pinned_env
from tests.golden.make import ROOT
from tests.run_files import canonical_files

OLD_COMMIT = "637eda5"
"""The commit that committed the golden runs: the layout every run before the refactor has."""

# The old code's own RunDirectory, killed with SIGKILL once the checkpoint of REEDRL_DIE_AT is on disk.
_DIE_AFTER_CHECKPOINT = """
import os, signal, sys
from reedrl.experiments.rundir import RunDirectory  # the old code's path
original = RunDirectory.save_checkpoint
def save_then_die(self, step, state, buffer):
    folder = original(self, step, state, buffer)
    if step == int(os.environ["REEDRL_DIE_AT"]):
        os.kill(os.getpid(), signal.SIGKILL)
    return folder
RunDirectory.save_checkpoint = save_then_die
from reedrl.interfaces.cli import main
sys.exit(main(sys.argv[1:]))
"""
CASE = "toy-pebble-reed-contrastive-rune"  # REED's heads and generator, RUNE's bonuses in the buffer


def _old_src(tmp_path):
    try:
        archive = subprocess.run(["git", "archive", OLD_COMMIT, "src"], cwd=ROOT, capture_output=True, timeout=120)
    except OSError:
        archive = None
    if archive is None or archive.returncode != 0:
        pytest.skip(f"no git history with {OLD_COMMIT} to run the old code from")
    tree = tmp_path / "code"
    tree.mkdir()
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True, timeout=120)
    return tree / "src"


def test_a_run_the_old_code_started_resumes_and_ends_as_this_codes_run(tmp_path):
    args = [*CASES[CASE][1:], "--no-progress"]
    env = pinned_env(cli_env())
    old_env = {**env, "PYTHONPATH": str(_old_src(tmp_path)) + os.pathsep + env["PYTHONPATH"], "REEDRL_DIE_AT": "1000"}
    killed = subprocess.run([sys.executable, "-c", _DIE_AFTER_CHECKPOINT, "train", *args, "--out", str(tmp_path), "--name", "old"],
                            capture_output=True, text=True, env=old_env, timeout=600, cwd=tmp_path)
    assert killed.returncode == -9, killed.stderr[-2000:]
    assert "env_kwargs" not in (tmp_path / "old" / "config.json").read_text()  # the old layout
    resumed = subprocess.run([sys.executable, "-m", "reedrl", "train", "--resume", str(tmp_path / "old"), "--no-progress"],
                             capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    fresh = subprocess.run([sys.executable, "-m", "reedrl", "train", *args, "--out", str(tmp_path), "--name", "new"],
                           capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert fresh.returncode == 0, fresh.stderr[-2000:]
    old, new = canonical_files(tmp_path / "old"), canonical_files(tmp_path / "new")
    # The old run kept its checkpoint of 1000 as well as writing the later ones.
    old = {name: text for name, text in old.items() if name != "config.json" and "ckpt-000001000" not in name}
    new = {name: text for name, text in new.items() if name != "config.json" and "ckpt-000001000" not in name}
    assert sorted(old) == sorted(new)
    assert [name for name in new if old[name] != new[name]] == []
