"""scripts/carry_runs.py: an unfinished run packed into the checkout, its run folder lost (a new
session or machine), unpacked and resumed, finishes as the uninterrupted run did."""

import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

from tests.algorithms.test_resume import ARGS, assert_same_summary_and_evaluations
from tests.conftest import cli_env, kill_once_labelled, run_cli, start_cli

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "carry_runs.py"


def carry(action, root, *args, protocol="p"):
    return subprocess.run(
        [sys.executable, str(SCRIPT), action, protocol, "--root", str(root), *args], capture_output=True, text=True,
        env=cli_env(), timeout=120,
    )


def test_a_packed_run_resumes_in_a_fresh_checkout_as_if_never_stopped(tmp_path, tiny_args):
    root = tmp_path / "checkout"
    (root / "benchmarks" / "protocols").mkdir(parents=True)
    (root / "benchmarks" / "protocols" / "p.yaml").write_text("name: p\n")
    runs = root / "runs" / "p" / "walker-walk"
    # the reference is also the finished run, which is never carried
    reference = run_cli("train", "walker-walk", *ARGS, "--out", str(runs), "--name", "ref", *tiny_args)
    assert reference.returncode == 0, reference.stderr[-2000:]
    victim = runs / "victim"
    process = start_cli("train", "walker-walk", *ARGS, "--out", str(runs), "--name", "victim", *tiny_args)
    kill_once_labelled(process, victim, queries=10)
    step = int((victim / "checkpoints" / "LATEST").read_text().removeprefix("ckpt-"))
    assert 0 < step < 900 and (victim / "tb").is_dir()

    # a run that holds a few seconds of run time costs less to restart than to carry
    skipped = carry("pack", root)
    assert skipped.returncode == 0, skipped.stderr
    assert skipped.stdout.startswith(f"not carried: walker-walk/victim at step {step} (")
    assert skipped.stdout.endswith(" min of run time, under --min-minutes 20)\n")
    assert not (root / "benchmarks" / "results" / "p" / "unfinished").exists()
    packed = carry("pack", root, "--min-minutes", "0")
    assert packed.returncode == 0, packed.stderr
    archive = root / "benchmarks" / "results" / "p" / "unfinished" / "walker-walk" / "victim.tar.xz"
    assert packed.stdout.startswith(f"packed walker-walk/victim at step {step}: ")
    assert [p.name for p in archive.parent.iterdir()] == ["victim.tar.xz"]  # the finished run is not carried
    with tarfile.open(archive) as tar:
        names = tar.getnames()
    assert "preferences.log" in names and f"checkpoints/ckpt-{step:09d}/state.pt" in names
    assert not any(name.split("/")[0] == "tb" for name in names)

    # a new session: everything ignored is gone, the committed archive is there
    shutil.copytree(runs / "ref", tmp_path / "ref")
    shutil.rmtree(root / "runs")
    restored = carry("unpack", root)
    assert restored.returncode == 0, restored.stderr
    assert restored.stdout.startswith(f"restored walker-walk/victim at step {step} ")
    again = carry("unpack", root)  # the folder already holds that checkpoint: left alone
    assert again.returncode == 0 and again.stdout == ""

    resumed = run_cli("train", "--resume", str(victim), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert_same_summary_and_evaluations(victim, tmp_path / "ref")

    repacked = carry("pack", root, "--min-minutes", "0")
    assert repacked.stdout == f"dropped {archive.relative_to(root)}: the run has finished\n"
    assert not archive.exists()
    assert carry("unpack", root).stdout == ""


def test_an_unknown_protocol_is_one_line_and_exit_2(tmp_path):
    result = carry("pack", tmp_path, protocol="nope")
    assert result.returncode == 2
    assert result.stderr == "carry_runs.py: protocol: no benchmarks/protocols/nope.yaml\n"
