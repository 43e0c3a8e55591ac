"""Every loop (PEBBLE, PrefPPO, SAC, PPO) killed right after a checkpoint -- one taken at a
feedback-session step and one taken between sessions -- resumes to a run directory equal, file
by file (timing columns aside), to the uninterrupted run's (issue 26)."""

import csv
import io
import json

import numpy as np
import pytest
import torch

from tests.conftest import run_cli, run_cli_dying_after_checkpoint

_TOY = ["toy/point-reach", "--no-progress", "--set", "threads=1", "--set", "reward.max_epochs=10"]
# PEBBLE: sessions at 1000 and 1500 (seed 500 + unsupervised 500, K = 500); checkpoints every
# 250 steps at episode ends (50 steps): 1000 is a session step (checkpointed before its session),
# 1250 lies between sessions.
_SAC_SCHEDULE = ["--steps", "2000", "--set", "checkpoint_every=250", "--set", "pebble.feedback=40",
                 "--set", "pebble.queries_per_session=20", "--set", "sac.batch_size=64"]
# PrefPPO: 8 envs x 50 steps = rollouts of 400; sessions at 2000 (end of the unsupervised phase)
# and 4000 (K = 2000); a checkpoint at every rollout start: 2000 comes after its session, 2400
# lies between sessions.
_PPO_SCHEDULE = ["--steps", "4800", "--set", "checkpoint_every=400", "--set", "eval_every=1600",
                 "--set", "pebble.feedback=40", "--set", "pebble.queries_per_session=20"]

CASES = {
    "pebble": (["--algo", "pebble", *_SAC_SCHEDULE], (1000, 1250)),
    "sac": (["--algo", "sac", *_SAC_SCHEDULE], (1000, 1250)),
    "prefppo": (["--algo", "prefppo", *_PPO_SCHEDULE], (2000, 2400)),
    "ppo": (["--algo", "ppo", *_PPO_SCHEDULE], (2000, 2400)),
}

# What differs between two sittings of the same run, by file; everything else must be equal.
_TIMING_COLUMNS = ("wall_time",)
_SUMMARY_TIMING = ("wall_time_s", "cpu_time_s", "wall_time_this_session_s", "sittings", "machine")


def _csv_without_timing(path):
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    return [{k: v for k, v in row.items() if k not in _TIMING_COLUMNS and not k.startswith("time/")} for row in rows]


def _same_state(got, ref, where="state.pt"):
    if isinstance(ref, dict):
        assert set(got) == set(ref), where
        for key in ref:
            if key in ("wall_time", "cpu_time"):
                continue
            _same_state(got[key], ref[key], f"{where}[{key!r}]")
    elif isinstance(ref, (list, tuple)):
        assert len(got) == len(ref), where
        for i, (a, b) in enumerate(zip(got, ref, strict=True)):
            _same_state(a, b, f"{where}[{i}]")
    elif isinstance(ref, torch.Tensor):
        assert torch.equal(got, ref), where
    elif isinstance(ref, np.ndarray):
        assert np.array_equal(got, ref, equal_nan=ref.dtype.kind == "f"), where
    elif isinstance(ref, float) and ref != ref:  # NaN
        assert got != got, where
    else:
        assert got == ref, where


def assert_same_run_directory(run, ref):
    files = sorted(p.relative_to(ref) for p in ref.rglob("*") if p.is_file() and "tb" not in p.relative_to(ref).parts)
    assert files == sorted(p.relative_to(run) for p in run.rglob("*") if p.is_file() and "tb" not in p.relative_to(run).parts)
    for name in files:
        a, b = run / name, ref / name
        if name.suffix == ".csv":
            assert _csv_without_timing(a) == _csv_without_timing(b), name
        elif name.name == "config.json":
            strip = lambda d: {k: v for k, v in d.items() if k != "created"}  # noqa: E731
            assert strip(json.loads(a.read_text())) == strip(json.loads(b.read_text())), name
        elif name.name == "summary.json":
            strip = lambda d: {k: v for k, v in d.items() if k not in _SUMMARY_TIMING}  # noqa: E731
            assert strip(json.loads(a.read_text())) == strip(json.loads(b.read_text())), name
        elif name.name == "sittings.jsonl":
            assert len(a.read_text().splitlines()) == len(b.read_text().splitlines()) + 1  # the resume's sitting
        elif name.name in ("state.pt", "reward_model.pt"):
            _same_state(torch.load(a, weights_only=False), torch.load(b, weights_only=False), str(name))
        else:
            assert a.read_bytes() == b.read_bytes(), name


@pytest.mark.parametrize("algo", list(CASES))
def test_killed_right_after_a_checkpoint_resumes_to_the_same_run_directory(tmp_path, algo):
    args, die_at = CASES[algo]
    out = tmp_path / "runs"
    reference = run_cli("train", *_TOY, *args, "--out", str(out), "--name", "ref")
    assert reference.returncode == 0, reference.stderr[-2000:]
    for step in die_at:
        name = f"killed-at-{step}"
        killed = run_cli_dying_after_checkpoint(step, "train", *_TOY, *args, "--out", str(out), "--name", name)
        assert killed.returncode == 9, killed.stderr[-2000:]
        assert (out / name / "checkpoints" / "LATEST").read_text().strip() == f"ckpt-{step:09d}"
        resumed = run_cli("train", "--resume", str(out / name), "--no-progress")
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert_same_run_directory(out / name, out / "ref")
