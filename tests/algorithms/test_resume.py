"""A run killed with SIGKILL resumes from its checkpoint, keeps every label, and continues as
the uninterrupted run would have."""

import csv
import json

import numpy as np
import pytest
import torch

from reedrl.data.preferences import PreferenceDataset
from tests.conftest import kill_once_labelled, run_cli, start_cli

ARGS = ["--algo", "pebble", "--steps", "900", "--no-progress"]


def eval_rows(run):
    with open(run / "eval.csv", newline="") as f:
        return [(r["step"], r["eval_return"], r["feedback_used"]) for r in csv.DictReader(f)]


def assert_same_summary_and_evaluations(run, reference):
    got, ref = (json.loads((r / "summary.json").read_text()) for r in (run, reference))
    for key in ("steps", "episodes", "feedback_used", "feedback_labelled", "final_eval_return", "reward_accuracy"):
        assert got[key] == ref[key], key
    assert eval_rows(run) == eval_rows(reference)


def labels(run):
    dataset = PreferenceDataset.open(run / "preferences.log")
    return dataset.num_queries, dataset.training_arrays()


# The second case combines REED with the RUNE bonus (its buffer column and decaying weight).
@pytest.mark.parametrize("kill_after_sessions,aux,bonus", [(1, "none", "none"), (2, "reed-contrastive", "rune")])
def test_sigkill_then_resume_matches_the_uninterrupted_run(tmp_path, tiny_args, kill_after_sessions, aux, bonus):
    out = tmp_path / "runs"
    tiny_args = [*tiny_args, "--aux", aux, "--bonus", bonus, "--set", "reed.epochs=2", "--set", "reed.batch_size=64"]
    reference = run_cli("train", "walker-walk", *ARGS, "--out", str(out), "--name", "ref", *tiny_args)
    assert reference.returncode == 0, reference.stderr[-2000:]

    victim = out / "victim"
    process = start_cli("train", "walker-walk", *ARGS, "--out", str(out), "--name", "victim", *tiny_args)
    kill_once_labelled(process, victim, queries=10 * kill_after_sessions)  # without warning, once the session's labels are on disk
    assert not (victim / "summary.json").exists()
    queries_before, _ = labels(victim)
    # the checkpoint to resume from predates some stored labels: the resume must reuse them
    checkpoint = victim / "checkpoints" / (victim / "checkpoints" / "LATEST").read_text().strip()
    saved = torch.load(checkpoint / "state.pt", weights_only=False)
    assert saved["loop"]["feedback_used"] < queries_before

    resumed = run_cli("train", "--resume", str(victim), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr[-2000:]

    assert_same_summary_and_evaluations(victim, out / "ref")
    assert (victim / "reward_probe.csv").read_text() == (out / "ref" / "reward_probe.csv").read_text()
    ref_count, ref_arrays = labels(out / "ref")
    got_count, got_arrays = labels(victim)
    assert got_count == ref_count >= queries_before  # labels given before the kill were kept, none stored twice
    for a, b in zip(got_arrays, ref_arrays, strict=True):
        np.testing.assert_array_equal(a, b)


# A process that dies (no cleanup at all) right after the feedback session at step 150, whose
# labels are on disk while the last checkpoint (step 150, taken before the session) predates them.
_CRASH_AFTER_SESSION = """
import os, sys
from reedrl.algorithms.pebble import PebbleLoop
original = PebbleLoop._feedback_session
def crash(self):
    original(self)
    if self.state.step >= 150:
        os._exit(9)
PebbleLoop._feedback_session = crash
from reedrl.interfaces.cli import main
main(sys.argv[1:])
"""

PIXEL_ARGS = [
    "--algo", "pebble", "--aux", "image-aug-contrastive", "--reward-obs", "pixels", "--steps", "200", "--no-progress",
    "--set", "episode_length=25", "--set", "eval_every=100", "--set", "eval_episodes=1", "--set", "checkpoint_every=25",
    "--set", "sac.hidden_units=32", "--set", "sac.batch_size=32", "--set", "pebble.num_seed_steps=25",
    "--set", "pebble.num_unsup_steps=75", "--set", "pebble.feedback=20", "--set", "pebble.queries_per_session=10",
    "--set", "pebble.session_every=50", "--set", "pebble.segment_length=10", "--set", "pebble.reset_updates=5",
    "--set", "reward.max_epochs=2", "--set", "reward.hidden_units=32", "--set", "reward.image_channels=8",
    "--set", "reed.epochs=1", "--set", "reed.batch_size=64", "--set", "reed.comparison_units=16",
    "--set", "reed.comparison_hidden=32", "--set", "threads=1",
]


def test_pixel_run_killed_after_a_session_resumes_as_the_uninterrupted_run(tmp_path):
    """Frames, their preference log and the augmentation stream all survive a crash."""
    import subprocess
    import sys

    from tests.conftest import cli_env

    out = tmp_path / "runs"
    reference = run_cli("train", "walker-walk", *PIXEL_ARGS, "--out", str(out), "--name", "ref")
    assert reference.returncode == 0, reference.stderr[-2000:]
    victim = out / "victim"
    crashed = subprocess.run(
        [sys.executable, "-c", _CRASH_AFTER_SESSION, "train", "walker-walk", *PIXEL_ARGS, "--out", str(out), "--name", "victim"],
        capture_output=True, text=True, env=cli_env(), timeout=300,
    )
    assert crashed.returncode == 9, crashed.stderr[-2000:]
    assert PreferenceDataset.open(victim / "preferences.log").num_queries == 20  # both sessions' labels kept
    checkpoint = victim / "checkpoints" / (victim / "checkpoints" / "LATEST").read_text().strip()
    assert torch.load(checkpoint / "state.pt", weights_only=False)["loop"]["feedback_used"] == 10
    assert (checkpoint / "buffer" / "frames" / "frames.00000.npy").is_file()  # the frames are checkpointed

    resumed = run_cli("train", "--resume", str(victim), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert_same_summary_and_evaluations(victim, out / "ref")
    with open(victim / "sessions.csv", newline="") as a, open(out / "ref" / "sessions.csv", newline="") as b:
        drop = ("image_aug/seconds",)
        got = [{k: v for k, v in r.items() if k not in drop and not k.startswith("time/")} for r in csv.DictReader(a)]
        ref = [{k: v for k, v in r.items() if k not in drop and not k.startswith("time/")} for r in csv.DictReader(b)]
    assert got == ref and len(got) == 2  # the image-aug updates after the resume match too
    ref_log, got_log = (PreferenceDataset.open(run / "preferences.log") for run in (out / "ref", victim))
    assert got_log.num_queries == ref_log.num_queries == 20
    for a, b in zip(got_log.training_arrays(frames=True), ref_log.training_arrays(frames=True), strict=True):
        np.testing.assert_array_equal(a, b)
