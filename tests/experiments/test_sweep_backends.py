"""Sweeps executed for real: local pool and Ray, failures, reward-reuse ordering, and a sweep
killed (SIGKILL of its whole process group, then SIGTERM) that skips finished runs and resumes
the interrupted one on the next invocation."""

import csv
import fcntl
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import yaml

from reedrl.errors import ConfigError
from reedrl.interfaces.cli import main
from reedrl.runs.config import parse_override
from reedrl.runs.rundir import RunDirectory
from reedrl.sweeps.backends import (
    RunJob,
    execute_run,
    last_error_line,
    log_locked,
    make_backend,
)
from reedrl.sweeps.runner import LiveSummary
from reedrl.sweeps.spec import SweepSpec, expand
from tests.conftest import TINY, cli_env, run_cli


def tiny_base(steps):
    base = dict(parse_override(text) for text in TINY[1::2])
    del base["threads"]  # the sweep sets it
    # TINY's budget of 30 needs 900 steps (sessions at 400, 600, 800); these sweeps are shorter
    return {**base, "steps": steps, "pebble.feedback": 10}


def write_spec(tmp_path, name, methods, grid, steps=600):
    path = tmp_path / f"{name}.yaml"
    spec = {"name": name, "out": str(tmp_path / name), "base": tiny_base(steps), "methods": methods, "grid": grid}
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path, tmp_path / name


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def start_sweep(*args, stdout):
    # its own process group, so the test can kill the sweep and its runs at once
    return subprocess.Popen(
        [sys.executable, "-m", "reedrl", "sweep", *args], stdout=stdout, stderr=subprocess.STDOUT, env=cli_env(),
        start_new_session=True,
    )


def wait_for(condition, timeout=120, what="condition"):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def checkpoint_step(run):
    latest = run / "checkpoints" / "LATEST"
    return int(latest.read_text().split("-")[1]) if latest.is_file() else 0


def test_failed_run_does_not_stop_the_others_and_reward_reuse_waits_for_its_source(tmp_path):
    methods = {"pebble": {"algo": "pebble"}, "reuse": {"reward_from": "pebble"}}
    path, out = write_spec(tmp_path, "toy", methods, {"task": ["toy/point-reach"], "method": ["reuse", "pebble"], "seed": [0, 1]})
    # pebble-s1 is a run whose checkpoint pointer names a checkpoint that is gone: `train --resume` fails
    broken = next(r for r in expand(SweepSpec.load(path)) if r.name == "point-reach/pebble-s1")
    RunDirectory.create(broken.directory, broken.config)
    (broken.directory / "checkpoints").mkdir()
    (broken.directory / "checkpoints" / "LATEST").write_text("ckpt-000000200")

    result = run_cli("sweep", str(path), "--workers", "2", timeout=240)
    assert result.returncode == 1, result.stdout[-3000:] + result.stderr[-3000:]
    runs = out / "point-reach"
    assert (runs / "pebble-s0" / "summary.json").is_file() and (runs / "reuse-s0" / "summary.json").is_file()
    assert not (runs / "reuse-s1").exists()  # its reward source failed: never started
    # the reuse run started only after its source had finished
    created = json.loads((runs / "reuse-s0" / "config.json").read_text())
    assert created["created"] >= (runs / "pebble-s0" / "summary.json").stat().st_mtime
    assert created["config"]["reward_from"] == str(runs / "pebble-s0") and created["config"]["label"] == "reuse"
    summary = result.stdout[result.stdout.index("sweep toy: 2 done"):]
    assert "failed runs:" in summary
    assert "  point-reach/pebble-s1: reedrl: error: cannot resume" not in summary  # message from rundir:
    assert "  point-reach/pebble-s1: reedrl: error: checkpoint " in summary and "missing or incomplete" in summary
    assert f"    log: {out / '.sweep-logs' / 'point-reach' / 'pebble-s1.log'}" in summary
    assert "  point-reach/reuse-s1: reward source point-reach/pebble-s1 failed" in summary
    assert "[toy] 2/4 done, 0 running, 2 failed, 0 pending" in result.stdout  # plain live lines (not a TTY)


def test_killed_sweep_skips_finished_runs_and_resumes_the_interrupted_one(tmp_path, capsys):
    methods = {"quick": {"algo": "sac"}, "long": {"algo": "sac", "overrides": {"steps": 1500}}}
    path, out = write_spec(tmp_path, "walk", methods, {"task": ["walker-walk"], "method": ["quick", "long"], "seed": [0]}, steps=300)
    quick, long = out / "walker-walk" / "quick-s0", out / "walker-walk" / "long-s0"
    long_log = out / ".sweep-logs" / "walker-walk" / "long-s0.log"

    with open(tmp_path / "first.txt", "wb") as stdout:
        sweep = start_sweep(str(path), "--workers", "1", stdout=stdout)
        wait_for(lambda: checkpoint_step(long) > 0 or sweep.poll() is not None, what="a checkpoint of the long run")
        os.killpg(sweep.pid, signal.SIGKILL)  # the sweep and its train subprocess, without warning
        sweep.wait()
    wait_for(lambda: not log_locked(long_log), timeout=20, what="the killed run's process to end")
    assert (quick / "summary.json").is_file() and not (long / "summary.json").exists()
    quick_mtime = (quick / "summary.json").stat().st_mtime_ns
    first_checkpoint = checkpoint_step(long)

    assert main(["sweep", str(path), "--dry-run"]) == 0
    listed = capsys.readouterr().out.splitlines()
    # the long run's kind has no finished run to estimate it from
    assert listed.pop() == "compute left: 1 run not estimated (no finished run of its kind): walker-walk/long-s0"
    assert [line.split()[:2] for line in listed[1::2]] == [["done", "walker-walk/quick-s0"], ["resumable", "walker-walk/long-s0"]]

    # second attempt: SIGTERM to the sweep alone stops its run and exits 128 + 15
    with open(tmp_path / "second.txt", "wb") as stdout:
        sweep = start_sweep(str(path), "--workers", "1", stdout=stdout)
        wait_for(lambda: checkpoint_step(long) > first_checkpoint or sweep.poll() is not None, what="a later checkpoint")
        sweep.send_signal(signal.SIGTERM)
        assert sweep.wait(timeout=30) == 128 + signal.SIGTERM
    second = (tmp_path / "second.txt").read_text()
    assert "interrupted: stopping 1 running run " in second and "started walker-walk/long-s0 (resume)" in second
    assert not log_locked(long_log) and not (long / "summary.json").exists()

    result = run_cli("sweep", str(path), "--workers", "1", timeout=240)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "sweep walk: 2 done (1 already finished, 1 resumed), 0 failed" in result.stdout
    assert (quick / "summary.json").stat().st_mtime_ns == quick_mtime  # not re-run
    headers = [line for line in long_log.read_text().splitlines() if line.startswith("=== reedrl sweep")]
    assert len(headers) == 3 and "train dmc/walker-walk" in headers[0]
    assert all(f"train --resume {long} --no-progress" in h for h in headers[1:])
    assert [int(r["step"]) for r in read_csv(long / "eval.csv")] == list(range(300, 1501, 300))
    assert [int(r["episode"]) for r in read_csv(long / "episodes.csv")] == list(range(1, 16))
    assert json.loads((long / "summary.json").read_text())["steps"] == 1500


def test_ray_backend_runs_two_tiny_runs_on_a_local_instance(tmp_path):
    pytest.importorskip("ray")
    path, out = write_spec(tmp_path, "ray", {"sac": {"algo": "sac"}}, {"task": ["walker-walk"], "method": ["sac"], "seed": [0, 1]}, steps=300)
    result = run_cli("sweep", str(path), "--backend", "ray", "--workers", "2", timeout=240)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "ray (a local Ray instance), 2 runs at a time" in result.stdout
    assert "sweep ray: 2 done (0 already finished, 0 resumed), 0 failed" in result.stdout
    for seed in (0, 1):
        run = out / "walker-walk" / f"sac-s{seed}"
        assert json.loads((run / "summary.json").read_text())["steps"] == 300
        assert json.loads((run / "config.json").read_text())["config"]["seed"] == seed


def test_execute_run_waits_for_a_run_locked_by_another_process_and_can_be_stopped(tmp_path):
    log = tmp_path / "logs" / "r.log"
    log.parent.mkdir()
    job = RunJob("r", str(tmp_path / "r"), str(log), ("train", "walker-walk"), threads=1)
    stop = threading.Event()
    with open(log, "a") as held:
        fcntl.flock(held.fileno(), fcntl.LOCK_EX)
        timer = threading.Timer(0.3, stop.set)
        timer.start()
        outcome = execute_run(job, stop)
        timer.join()
    assert outcome.state == "stopped"
    assert log.read_text() == "" and not (tmp_path / "r").exists()  # nothing ran


def test_execute_run_skips_a_finished_run(tmp_path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "summary.json").write_text("{}")
    job = RunJob("r", str(tmp_path / "r"), str(tmp_path / "r.log"), ("train", "walker-walk"), threads=1)
    assert execute_run(job).state == "skipped"


TRACEBACK = """run directory: runs/x
Traceback (most recent call last):
  File "a.py", line 1, in <module>
    boom()
ValueError: the first failure

During handling of the above exception, another exception occurred:

Traceback (most recent call last):
  File "a.py", line 3, in <module>
    raise RuntimeError("the real one")
RuntimeError: the real one
"""


@pytest.mark.parametrize(
    "text,expected",
    [
        ("run directory: x\nreedrl: error: unknown task 'x'; valid choices: a\n", "reedrl: error: unknown task 'x'; valid choices: a"),
        (TRACEBACK, "RuntimeError: the real one"),
        (TRACEBACK + "tensorboard: flushing\n", "RuntimeError: the real one"),
        ("step 100\nstep 200\n", None),
    ],
)
def test_last_error_line(text, expected):
    assert last_error_line(text) == expected


def test_live_summary_redraws_in_place_on_a_terminal():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    stream = Terminal()
    summary = LiveSummary("s", 3, stream)
    summary.update(0, 1, 0, 2)
    summary.update(0, 1, 0, 2)  # unchanged: not redrawn
    summary.event("finished a")
    summary.close()
    line = "[s] 0/3 done, 1 running, 0 failed, 2 pending"
    assert stream.getvalue() == f"\r\x1b[K{line}\r\x1b[Kfinished a\n{line}\n"


def test_ray_backend_without_ray_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(ConfigError, match=r"pip install 'reedrl\[ray\]'"):
        make_backend("ray", workers=1, threads=1)
    with pytest.raises(ConfigError, match="--address is for --backend ray"):
        make_backend("local", workers=1, threads=1, address="auto")
