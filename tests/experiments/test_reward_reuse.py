"""Reward reuse (paper App. H.2) and the reward-stability probe (App. H.1) on the toy task."""

import csv
import hashlib
import json

import numpy as np
import pytest
import torch

from reedrl.data.replay import ReplayBuffer
from reedrl.errors import ConfigError, RunDirectoryError
from reedrl.runs.presets import resolve_config
from reedrl.runs.reward_reuse import REWARD_MODEL_FILE, load_frozen_reward
from reedrl.runs.rundir import RunDirectory
from reedrl.runs.train import check_components, new_run, train
from tests.algorithms.test_learning import random_policy_return

TASK = "toy/point-reach"


@pytest.fixture(scope="module")
def source_run(tmp_path_factory):
    """A finished PEBBLE run (the same one the learning test checks learns)."""
    out = tmp_path_factory.mktemp("runs")
    config = resolve_config(TASK, algo="pebble", overrides={"seed": 1, "threads": 1})
    summary = train(new_run(config, out, "source"), progress=False)
    return out / "source", summary


def sha256(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_sac_learns_from_the_frozen_reward_and_never_updates_it(source_run, tmp_path):
    source, _ = source_run
    before = sha256(source / REWARD_MODEL_FILE)
    config = resolve_config(TASK, algo="sac", overrides={"seed": 2, "threads": 1, "reward_from": str(source)})
    run_dir = new_run(config, tmp_path)
    assert run_dir.path.name == "point-reach-sac-reuse-s2"
    summary = train(run_dir, progress=False)

    assert sha256(source / REWARD_MODEL_FILE) == before
    recorded = json.loads((run_dir.path / "reward_source.json").read_text())
    assert recorded["path"] == str(source.resolve()) and recorded["config"]["algo"] == "pebble"
    # the buffer holds the frozen r_hat, not the ground truth
    frozen = load_frozen_reward(config, torch.device("cpu"))
    replay = ReplayBuffer.load(run_dir.latest_checkpoint() / "buffer")
    n = len(replay)
    np.testing.assert_allclose(replay.rewards[:n], frozen.predict(replay.obs[:n], replay.actions[:n]), rtol=1e-5, atol=1e-6)
    assert not np.allclose(replay.rewards[:n], replay.true_rewards[:n])
    # and SAC learns the task from it: the same bar as PEBBLE's learning test
    random_return = random_policy_return()
    assert summary["final_eval_return"] > random_return + 0.4 * (-5 - random_return), summary


def test_frozen_reward_has_no_trainable_parameter(source_run):
    source, _ = source_run
    config = resolve_config(TASK, algo="sac", overrides={"reward_from": str(source)})
    model = load_frozen_reward(config, torch.device("cpu"))
    assert not model.training
    assert all(not p.requires_grad for p in model.parameters())
    saved = torch.load(source / REWARD_MODEL_FILE, weights_only=False)["state_dict"]
    for name, tensor in model.state_dict().items():
        torch.testing.assert_close(tensor, saved[name])


def test_probe_records_the_reward_after_every_update(source_run):
    source, summary = source_run
    with open(source / "reward_probe.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    sessions = summary["feedback_used"] // 20
    assert [int(r["session"]) for r in rows] == list(range(sessions))
    columns = [k for k in rows[0] if k.startswith("r")]
    assert len(columns) == 512
    table = np.array([[float(r[c]) for c in columns] for r in rows])
    assert np.all(np.isfinite(table))
    assert np.var(table, axis=0).mean() > 0  # the reward changes between updates
    # the last row is the final reward model's prediction on the probe transitions
    run_dir = RunDirectory.open(source)
    saved = torch.load(run_dir.latest_checkpoint() / "state.pt", weights_only=False)
    probe = next(h for h in saved["hooks"] if "latest" in h)
    config = resolve_config(TASK, algo="sac", overrides={"reward_from": str(source)})
    final = load_frozen_reward(config, torch.device("cpu")).predict(probe["obs"], probe["actions"])
    np.testing.assert_allclose(table[-1], final, rtol=1e-5, atol=1e-6)


def test_bad_reward_sources_are_named(source_run, tmp_path):
    source, _ = source_run
    with pytest.raises(ConfigError, match="reward_from needs algo=sac"):
        resolve_config(TASK, algo="pebble", overrides={"reward_from": str(source)})
    unfinished = new_run(resolve_config(TASK, algo="pebble"), tmp_path, "unfinished")
    with pytest.raises(RunDirectoryError, match="has not finished"):
        check_components(resolve_config(TASK, algo="sac", overrides={"reward_from": str(unfinished.path)}))
    with pytest.raises(RunDirectoryError, match="not a reedrl run directory"):
        check_components(resolve_config(TASK, algo="sac", overrides={"reward_from": str(tmp_path / "nowhere")}))
    with pytest.raises(RunDirectoryError, match="not for dmc/walker-walk"):
        check_components(resolve_config("walker-walk", algo="sac", overrides={"reward_from": str(source)}))


def test_a_pixel_reward_is_reused_on_frames(tmp_path):
    from tests.conftest import run_cli
    from tests.interfaces.test_cli import PIXEL_TINY

    out = tmp_path / "runs"
    source = run_cli("train", "walker-walk", "--reward-obs", "pixels", "--out", str(out), "--name", "source", "--no-progress", *PIXEL_TINY)
    assert source.returncode == 0, source.stderr[-3000:]
    with open(out / "source" / "reward_probe.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 1  # the probe scores frames with the pixel reward
    args = ["train", "walker-walk", "--algo", "sac", "--reward-from", str(out / "source"), "--out", str(out), "--no-progress", *PIXEL_TINY]
    refused = run_cli(*args)
    assert refused.returncode == 2 and "set reward.obs=pixels" in refused.stderr
    reused = run_cli(*args, "--reward-obs", "pixels", "--name", "reuse")
    assert reused.returncode == 0, reused.stderr[-3000:]
    run_dir = RunDirectory.open(out / "reuse")
    replay = ReplayBuffer.load(run_dir.latest_checkpoint() / "buffer")
    n = len(replay)
    frozen = load_frozen_reward(run_dir.config, torch.device("cpu"), replay.frames.frame_shape)
    expected = frozen.predict(replay.frames.frames(np.arange(n)), replay.actions[:n])
    np.testing.assert_allclose(replay.rewards[:n], expected, rtol=1e-4, atol=1e-5)
