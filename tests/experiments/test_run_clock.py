"""A run records its process CPU time beside its wall time: a pause (SIGSTOP, as
``scripts/save-sweeps.sh`` and a paused sweep do) counts in the wall time only, and a run
resumed from a checkpoint that predates the CPU count reports it as unknown."""

import json
import signal
import time

import torch

from tests.conftest import TINY, run_cli, start_cli

ARGS = ["walker-walk", "--algo", "sac", "--steps", "1400", "--no-progress", *TINY]


def wait_for_checkpoint(run, process, timeout: float = 240) -> None:
    deadline = time.time() + timeout
    while not (run / "checkpoints" / "LATEST").exists():
        assert process.poll() is None and time.time() < deadline, "the run ended before its first checkpoint"
        time.sleep(0.02)


def killed_after_first_checkpoint(parent, name: str):
    """A short SAC run started through the CLI and SIGKILLed once it has a checkpoint; its folder."""
    run = parent / name
    process = start_cli("train", *ARGS, "--out", str(parent), "--name", name)
    wait_for_checkpoint(run, process)
    process.send_signal(signal.SIGKILL)
    process.wait()
    return run


def test_a_pause_counts_in_wall_time_but_not_in_cpu_time(tmp_path):
    run = tmp_path / "paused"
    process = start_cli("train", *ARGS, "--out", str(tmp_path), "--name", "paused")
    wait_for_checkpoint(run, process)
    process.send_signal(signal.SIGSTOP)
    time.sleep(3.0)
    process.send_signal(signal.SIGCONT)
    assert process.wait(timeout=300) == 0, process.stderr.read().decode()[-2000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["cpu_time_s"] > 0
    # one torch thread: CPU time is the loop's running time, and the 3 s stopped are left out
    assert summary["wall_time_s"] - summary["cpu_time_s"] > 2.5, summary


def test_a_resume_from_a_checkpoint_without_a_cpu_count_reports_it_unknown(tmp_path):
    run = killed_after_first_checkpoint(tmp_path, "old")
    checkpoint = run / "checkpoints" / (run / "checkpoints" / "LATEST").read_text().strip()
    saved = torch.load(checkpoint / "state.pt", weights_only=False)
    assert saved["loop"]["cpu_time"] >= 0
    del saved["loop"]["cpu_time"]  # as the checkpoints of runs started before it was recorded
    torch.save(saved, checkpoint / "state.pt")
    resumed = run_cli("train", "--resume", str(run), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["cpu_time_s"] is None and summary["wall_time_s"] > 0
