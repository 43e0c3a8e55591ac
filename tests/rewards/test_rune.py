"""RUNE's bonus: the ensemble's mean and std per transition, and the decaying weight."""

import numpy as np
import pytest
import torch

from reedrl.errors import ConfigError
from reedrl.rewards import RewardEnsemble, RewardModelConfig
from reedrl.rewards.rune import RuneBonus, RuneConfig


def ensemble(seed: int = 0) -> RewardEnsemble:
    generator = torch.Generator().manual_seed(seed)
    return RewardEnsemble(4, 2, RewardModelConfig(hidden_units=16), device="cpu", generator=generator)


def test_score_is_the_mean_and_population_std_over_members():
    model = ensemble()
    rng = np.random.default_rng(0)
    obs, actions = rng.standard_normal((300, 4), dtype=np.float32), rng.uniform(-1, 1, (300, 2)).astype(np.float32)
    members = model.predict_members(obs, actions).astype(np.float64)  # (3, 300)
    rewards, bonuses = RuneBonus().score(model, obs, actions)
    assert rewards.dtype == bonuses.dtype == np.float32 and rewards.shape == bonuses.shape == (300,)
    np.testing.assert_allclose(rewards, members.mean(axis=0), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(rewards, model.predict(obs, actions), rtol=1e-5, atol=1e-7)
    spread = np.sqrt(((members - members.mean(axis=0)) ** 2).sum(axis=0) / 3)  # ddof=0
    np.testing.assert_allclose(bonuses, spread, rtol=1e-4, atol=1e-7)
    assert bonuses.min() > 0  # independently initialised members disagree


def test_identical_members_give_no_bonus():
    model = ensemble()
    with torch.no_grad():  # every member a copy of member 0
        for parameter in model.parameters():
            if parameter.dim() >= 1 and parameter.shape[0] == model.num_members:
                parameter.copy_(parameter[:1].expand_as(parameter))
    obs, actions = np.ones((5, 4), np.float32), np.zeros((5, 2), np.float32)
    _, bonuses = RuneBonus().score(model, obs, actions)
    np.testing.assert_array_equal(bonuses, 0.0)


def test_weight_decays_geometrically_from_beta0():
    bonus = RuneBonus(RuneConfig(beta0=0.05, decay=1e-5))
    assert bonus.weight(0) == 0.05
    assert bonus.weight(100_000) == pytest.approx(0.05 * (1 - 1e-5) ** 100_000)
    assert bonus.weight(100_000) == pytest.approx(0.05 * np.exp(-1), rel=1e-4)  # ~e^-1 after 1/rho steps
    assert RuneBonus(RuneConfig(decay=0.0)).weight(10**6) == 0.05


@pytest.mark.parametrize("field,value", [("beta0", -0.1), ("decay", 1.0), ("decay", -1e-3)])
def test_bad_schedules_name_the_field(field, value):
    with pytest.raises(ConfigError, match=f"rune.{field}"):
        RuneConfig(**{field: value})


def test_a_pixel_reward_model_scores_frames_and_a_frame_buffer_relabels_with_bonuses():
    from reedrl.data.replay import ReplayBuffer
    from tests.rewards.test_pixel_reward import ensemble as pixel_ensemble
    from tests.rewards.test_pixel_reward import random_frames

    model = pixel_ensemble(frame=(1, 50, 50))
    frames = random_frames((12, 1, 50, 50))
    buffer = ReplayBuffer(obs_dim=3, act_dim=2, capacity=8, frame_shape=(1, 50, 50), bonuses=True)
    actions = np.random.default_rng(1).uniform(-1, 1, (11, 2)).astype(np.float32)
    for t in range(11):  # wraps; an episode ends at t = 5
        buffer.add(np.zeros(3, np.float32), actions[t], 0.0, 0.0, np.zeros(3, np.float32), False, t == 5,
                   frame=frames[t], next_frame=frames[t + 1])
    bonus = RuneBonus()
    buffer.relabel_with_bonus(lambda o, a: bonus.score(model, o, a), chunk_size=3, frames=True)
    members = model.predict_members(buffer.frames.stored, buffer.actions)
    np.testing.assert_allclose(buffer.rewards, members.mean(axis=0), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(buffer.bonuses, members.std(axis=0), rtol=1e-4, atol=1e-7)
    assert buffer.bonuses.min() > 0
