import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

# Small but complete schedules for end-to-end CLI runs on the real simulators (CI-sized).
TINY = [
    "--set", "episode_length=100",
    "--set", "eval_every=300",
    "--set", "eval_episodes=1",
    "--set", "checkpoint_every=200",
    "--set", "sac.hidden_units=64",
    "--set", "sac.batch_size=64",
    "--set", "pebble.num_seed_steps=200",
    "--set", "pebble.num_unsup_steps=200",
    "--set", "pebble.feedback=30",
    "--set", "pebble.queries_per_session=10",
    "--set", "pebble.session_every=200",
    "--set", "pebble.segment_length=20",
    "--set", "pebble.reset_updates=10",
    "--set", "reward.max_epochs=5",
    "--set", "threads=1",
]


def cli_env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MUJOCO_GL", "egl")
    return env


def run_cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "reedrl", *args], capture_output=True, text=True, env=cli_env(), timeout=timeout
    )


# SIGKILLs itself once the checkpoint of step REEDRL_DIE_AT is complete on disk, whichever loop
# wrote it: no cleanup at all, and nothing of the loop after the checkpoint has run.
_DIE_AFTER_CHECKPOINT = """
import os, signal, sys
from reedrl.runs.rundir import RunDirectory
original = RunDirectory.save_checkpoint
die_at = int(os.environ["REEDRL_DIE_AT"])
def save_then_die(self, step, state, buffer):
    folder = original(self, step, state, buffer)
    if step == die_at:
        os.kill(os.getpid(), signal.SIGKILL)
    return folder
RunDirectory.save_checkpoint = save_then_die
from reedrl.interfaces.cli import main
sys.exit(main(sys.argv[1:]))
"""


def run_cli_dying_after_checkpoint(step: int, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``reedrl ARGS`` killed by SIGKILL (returncode -9) right after writing the checkpoint of ``step``."""
    return subprocess.run([sys.executable, "-c", _DIE_AFTER_CHECKPOINT, *args], capture_output=True, text=True,
                          env={**cli_env(), "REEDRL_DIE_AT": str(step)}, timeout=timeout)


def start_cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "reedrl", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=cli_env()
    )


def kill_once_labelled(process: subprocess.Popen, run_dir: Path, queries: int, timeout: float = 240) -> None:
    """SIGKILL ``process`` (a training CLI) as soon as ``run_dir``'s preference log holds
    ``queries`` labels (or it has exited, or ``timeout`` passed)."""
    from reedrl.data.preferences import PreferenceDataset

    deadline = time.time() + timeout
    log = run_dir / "preferences.log"
    while time.time() < deadline and process.poll() is None:
        if log.exists():
            try:
                if PreferenceDataset.open(log).num_queries >= queries:
                    break
            except Exception:  # a log being created has no header yet
                pass
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()


@pytest.fixture
def tiny_args() -> list[str]:
    return list(TINY)
