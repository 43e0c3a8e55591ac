"""Every loop (PEBBLE, PrefPPO, SAC, PPO) SIGKILLed right after a checkpoint -- one taken at a
feedback-session step and one taken between sessions -- resumes to a run directory equal, file
by file (timing columns aside), to the uninterrupted run's (issue 26)."""

import pytest

from tests.conftest import run_cli, run_cli_dying_after_checkpoint
from tests.run_files import canonical_files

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

def assert_same_run_directory(run, ref):
    got, want = canonical_files(run), canonical_files(ref)
    assert sorted(got) == sorted(want)
    for name in want:
        assert got[name] == want[name], name
    # the resume's own sitting
    assert len((run / "sittings.jsonl").read_text().splitlines()) == len((ref / "sittings.jsonl").read_text().splitlines()) + 1


@pytest.mark.parametrize("algo", list(CASES))
def test_killed_right_after_a_checkpoint_resumes_to_the_same_run_directory(tmp_path, algo):
    args, die_at = CASES[algo]
    out = tmp_path / "runs"
    reference = run_cli("train", *_TOY, *args, "--out", str(out), "--name", "ref")
    assert reference.returncode == 0, reference.stderr[-2000:]
    for step in die_at:
        name = f"killed-at-{step}"
        killed = run_cli_dying_after_checkpoint(step, "train", *_TOY, *args, "--out", str(out), "--name", name)
        assert killed.returncode == -9, killed.stderr[-2000:]
        assert (out / name / "checkpoints" / "LATEST").read_text().strip() == f"ckpt-{step:09d}"
        resumed = run_cli("train", "--resume", str(out / name), "--no-progress")
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert_same_run_directory(out / name, out / "ref")
