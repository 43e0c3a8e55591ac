"""SIGKILL-resume through the CLI of a SURF run (its unlabelled pool, crop stream and
permutations) and an MRN run (its bilevel steps): the resumed run is the uninterrupted one."""

import numpy as np
import pytest
import torch

from tests.algorithms.test_resume import ARGS, assert_same_summary_and_evaluations, labels
from tests.conftest import kill_once_labelled, run_cli, start_cli

CASES = {
    # SURF: a pool of M * 3 pairs per session; 20 x N / 128 iterations per session
    "surf": ["--reward-trainer", "surf", "--set", "surf.reward_update=20", "--set", "surf.inv_label_ratio=3"],
    # MRN: bilevel steps at 500, 600 and 700 (600 after its session; none once feedback is spent at 800)
    "mrn": ["--reward-trainer", "mrn", "--set", "mrn.num_meta_steps=100"],
}


@pytest.mark.parametrize("trainer", sorted(CASES))
def test_sigkill_then_resume_matches_the_uninterrupted_run(tmp_path, tiny_args, trainer):
    out = tmp_path / "runs"
    args = [*ARGS, *tiny_args, *CASES[trainer]]
    reference = run_cli("train", "walker-walk", *args, "--out", str(out), "--name", "ref")
    assert reference.returncode == 0, reference.stderr[-2000:]

    victim = out / "victim"
    process = start_cli("train", "walker-walk", *args, "--out", str(out), "--name", "victim")
    kill_once_labelled(process, victim, queries=20)  # once the second session's labels are on disk
    assert not (victim / "summary.json").exists()
    checkpoint = victim / "checkpoints" / (victim / "checkpoints" / "LATEST").read_text().strip()
    saved = torch.load(checkpoint / "state.pt", weights_only=False)
    assert saved["loop"]["feedback_used"] < 20
    if trainer == "surf":
        assert len(saved["reward_trainer"]["pool"]["starts"]) == 30  # the first session's pool is checkpointed

    resumed = run_cli("train", "--resume", str(victim), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert_same_summary_and_evaluations(victim, out / "ref")
    assert (victim / "sessions.csv").read_text().count("\n") == (out / "ref" / "sessions.csv").read_text().count("\n")
    ref_count, ref_arrays = labels(out / "ref")
    got_count, got_arrays = labels(victim)
    assert got_count == ref_count == 30
    for a, b in zip(got_arrays, ref_arrays, strict=True):
        np.testing.assert_array_equal(a, b)
    final = [torch.load(run / "reward_model.pt", weights_only=False) for run in (victim, out / "ref")]
    for key in final[1]["state_dict"]:  # the final reward models are bit-identical
        torch.testing.assert_close(final[0]["state_dict"][key], final[1]["state_dict"][key], rtol=0, atol=0)
