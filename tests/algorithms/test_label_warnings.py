"""A session whose labels are all or almost all "equal" or skipped says so (issue 26 fault 7):
one warning line as it happens, and ``summary.json``'s ``label_warnings``."""

import json

import numpy as np

from reedrl.algorithms.session import uninformative_labels
from tests.conftest import run_cli


def test_a_session_of_almost_only_equal_or_skipped_labels_is_named():
    assert uninformative_labels(np.array([0.5] * 9 + [np.nan]), 3).startswith("session 3: 10 of 10 labels are 'equal' (9) or skipped (1)")
    assert uninformative_labels(np.array([0.5] * 9 + [1.0]), 0) is not None  # 90%: almost all
    assert uninformative_labels(np.array([0.5] * 8 + [1.0, 0.0]), 0) is None
    assert uninformative_labels(np.zeros(0), 0) is None


def test_hopper_stand_s_zero_reward_gives_equal_labels_and_the_run_says_so(tmp_path, tiny_args):
    # hopper-stand's reward is 0 until the hopper stands: every early oracle label is "equal".
    result = run_cli("train", "dmc/hopper-stand", "--steps", "700", *tiny_args, "--set", "pebble.feedback=20",
                     "--set", "eval_every=350", "--no-progress", "--out", str(tmp_path), "--name", "hop")
    assert result.returncode == 0, result.stderr[-2000:]
    warnings = [line for line in result.stderr.splitlines() if line.startswith("reedrl: warning: hop: session ")]
    assert len(warnings) == 2 and "10 of 10 labels are 'equal' (10)" in warnings[0] and "constant" in warnings[0]
    summary = json.loads((tmp_path / "hop" / "summary.json").read_text())
    assert [w.split(":")[0] for w in summary["label_warnings"]] == ["session 0", "session 1"]


def test_a_run_with_informative_labels_has_no_label_warnings(tmp_path):
    result = run_cli("train", "toy/point-reach", "--steps", "2000", "--set", "pebble.feedback=40", "--set", "pebble.queries_per_session=20", "--set",
                     "reward.max_epochs=5", "--no-progress",
                     "--out", str(tmp_path), "--name", "toy")
    assert result.returncode == 0, result.stderr[-2000:]
    assert "labels are 'equal'" not in result.stderr
    assert json.loads((tmp_path / "toy" / "summary.json").read_text())["label_warnings"] == []
