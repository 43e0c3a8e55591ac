"""A run killed with SIGKILL resumes from its checkpoint, keeps every label, and continues as
the uninterrupted run would have."""

import csv
import json
import signal
import time

import numpy as np
import pytest
import torch

from reedrl.data.preferences import PreferenceDataset
from tests.conftest import run_cli, start_cli

ARGS = ["--algo", "pebble", "--steps", "900", "--no-progress"]


def eval_rows(run):
    with open(run / "eval.csv", newline="") as f:
        return [(r["step"], r["eval_return"], r["feedback_used"]) for r in csv.DictReader(f)]


def labels(run):
    dataset = PreferenceDataset.open(run / "preferences.log")
    return dataset.num_queries, dataset.training_arrays()


@pytest.mark.parametrize("kill_after_sessions,aux", [(1, "none"), (2, "reed-contrastive")])
def test_sigkill_then_resume_matches_the_uninterrupted_run(tmp_path, tiny_args, kill_after_sessions, aux):
    out = tmp_path / "runs"
    tiny_args = [*tiny_args, "--aux", aux, "--set", "reed.epochs=2", "--set", "reed.batch_size=64"]
    reference = run_cli("train", "walker-walk", *ARGS, "--out", str(out), "--name", "ref", *tiny_args)
    assert reference.returncode == 0, reference.stderr[-2000:]

    victim = out / "victim"
    process = start_cli("train", "walker-walk", *ARGS, "--out", str(out), "--name", "victim", *tiny_args)
    # wait until labels of the wanted session are on disk, then kill without warning
    deadline = time.time() + 240
    while time.time() < deadline:
        log = victim / "preferences.log"
        if log.exists():
            try:
                if PreferenceDataset.open(log).num_queries >= 10 * kill_after_sessions:
                    break
            except Exception:
                pass
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert not (victim / "summary.json").exists()
    queries_before, _ = labels(victim)
    # the checkpoint to resume from predates some stored labels: the resume must reuse them
    checkpoint = victim / "checkpoints" / (victim / "checkpoints" / "LATEST").read_text().strip()
    saved = torch.load(checkpoint / "state.pt", weights_only=False)
    assert saved["loop"]["feedback_used"] < queries_before

    resumed = run_cli("train", "--resume", str(victim), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr[-2000:]

    ref_summary = json.loads((out / "ref" / "summary.json").read_text())
    got_summary = json.loads((victim / "summary.json").read_text())
    for key in ("steps", "episodes", "feedback_used", "feedback_labelled", "final_eval_return", "reward_accuracy"):
        assert got_summary[key] == ref_summary[key], key
    assert eval_rows(victim) == eval_rows(out / "ref")
    assert (victim / "reward_probe.csv").read_text() == (out / "ref" / "reward_probe.csv").read_text()
    ref_count, ref_arrays = labels(out / "ref")
    got_count, got_arrays = labels(victim)
    assert got_count == ref_count >= queries_before  # labels given before the kill were kept, none stored twice
    for a, b in zip(got_arrays, ref_arrays, strict=True):
        np.testing.assert_array_equal(a, b)
