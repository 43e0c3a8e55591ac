"""RUNE in the PEBBLE loop: batches see r_hat + beta_t * std, and the buffer's rewards and
bonuses are always those of the current reward model (from add and from relabel)."""

import csv
import shutil

import numpy as np
import pytest
import torch

from reedrl.algorithms.pebble import LoopState, PebbleLoop
from reedrl.data.replay import ReplayBuffer
from reedrl.rewards import RewardEnsemble
from reedrl.rewards.rune import RuneBonus
from reedrl.runs.presets import resolve_config
from reedrl.runs.rundir import RunDirectory
from reedrl.runs.train import build_components, new_run, train
from tests.algorithms.test_resume import eval_rows


@pytest.mark.parametrize("bonus", ["none", "rune"])
def test_batches_add_the_weighted_bonus_to_the_stored_reward(tmp_path, bonus):
    overrides = {"bonus": bonus, "rune.beta0": 0.5, "rune.decay": 0.01, "threads": 1}
    config = resolve_config("toy/point-reach", algo="pebble", overrides=overrides)
    parts = build_components(config, new_run(config, tmp_path), resume=False)
    assert (parts.buffer.bonuses is not None) == (bonus == "rune")
    for t in range(50):  # obs[0] names the transition; reward t, bonus 1000 + t
        obs = np.full(parts.buffer.obs_dim, t, np.float32)
        parts.buffer.add(obs, np.zeros(parts.buffer.act_dim, np.float32), float(t), 0.0, obs, False, t % 10 == 9,
                         bonus=1000.0 + t)
    loop = PebbleLoop(parts, LoopState(step=70, sessions=1), lambda *args: None)
    batch = loop._sample_batch()
    t = batch.obs[:, 0]
    weight = 0.5 * 0.99**70 if bonus == "rune" else 0.0
    torch.testing.assert_close(batch.rewards[:, 0], t + np.float32(weight) * (1000 + t))


def test_rune_run_keeps_rewards_and_bonuses_of_the_current_model(tmp_path):
    overrides = {"bonus": "rune", "steps": 2000, "threads": 1, "pebble.feedback": 20, "pebble.queries_per_session": 10, "eval_episodes": 1,
                 "checkpoint_every": 400}
    config = resolve_config("toy/point-reach", algo="pebble", overrides=overrides)
    run_dir = new_run(config, tmp_path)
    summary = train(run_dir, progress=False)
    assert summary["feedback_used"] == 20  # sessions at steps 1000 and 1500

    checkpoint = run_dir.latest_checkpoint()
    saved = torch.load(checkpoint / "state.pt", weights_only=False)
    assert saved["loop"]["sessions"] >= 2  # relabelled after a later session, and added to since
    buffer = ReplayBuffer.load(checkpoint / "buffer")
    size = len(buffer)
    model = RewardEnsemble(buffer.obs_dim, buffer.act_dim, config.reward, device="cpu", generator=torch.Generator())
    model.load_state_dict(saved["reward_model"])
    rewards, bonuses = RuneBonus(config.rune).score(model, buffer.obs[:size], buffer.actions[:size])
    # every row, whether written by the last relabel or by add since, holds the current model's scores
    np.testing.assert_allclose(buffer.rewards[:size], rewards, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(buffer.bonuses[:size], bonuses, rtol=1e-4, atol=1e-6)
    assert bonuses.mean() > 1e-3
    with open(run_dir.path / "sessions.csv", newline="") as f:
        sessions = list(csv.DictReader(f))
    assert [int(r["step"]) for r in sessions] == [1000, 1500]
    assert [float(r["rune/beta"]) for r in sessions] == pytest.approx([0.05 * (1 - 1e-5) ** t for t in (1000, 1500)])
    assert float(sessions[-1]["rune/bonus_mean"]) == pytest.approx(float(bonuses[:1500].mean()), rel=1e-4)  # the rows then

    # Resumed from that checkpoint (mid-interval: SAC then trains 400 steps on the loaded
    # bonuses, with no relabel to rewrite them) the run ends as it did.
    copy = tmp_path / "resumed"
    shutil.copytree(run_dir.path, copy)
    (copy / "summary.json").unlink()
    resumed = train(RunDirectory.open(copy), resume=True, progress=False)
    for key in ("final_eval_return", "steps", "feedback_used", "reward_accuracy"):
        assert resumed[key] == summary[key], key
    assert eval_rows(copy) == eval_rows(run_dir.path)
