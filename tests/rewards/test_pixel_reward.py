"""The reward model on image observations (reward.obs=pixels): shapes, dtypes, layout, learning."""

import numpy as np
import pytest
import torch

from reedrl.data.segments import SegmentPairs, Segments
from reedrl.errors import ConfigError
from reedrl.rewards import PreferenceRewardTrainer, RewardEnsemble, RewardModelConfig

ACT = 2


def pixel_config(**overrides) -> RewardModelConfig:
    base = {"obs": "pixels", "network": "saf", "hidden_units": 16, "state_embed_size": 6,
            "action_embed_size": 3, "image_channels": 4}
    return RewardModelConfig(**{**base, **overrides})


def ensemble(frame=(3, 50, 50), seed=0, **overrides) -> RewardEnsemble:
    return RewardEnsemble(frame, ACT, pixel_config(**overrides), "cpu", torch.Generator().manual_seed(seed))


def random_frames(shape, seed=0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=shape, dtype=np.uint8)


def test_paper_frames_in_rewards_out_uint8_scaled_on_the_device():
    model = ensemble()
    assert model.observes_frames and model.obs_shape == (3, 50, 50)
    frames = random_frames((7, 3, 50, 50))
    actions = np.random.default_rng(1).uniform(-1, 1, (7, ACT)).astype(np.float32)
    rewards = model.predict(frames, actions)
    assert rewards.shape == (7,) and rewards.dtype == np.float32 and np.all(np.abs(rewards) < 1)
    assert model.predict_members(frames, actions).shape == (3, 7)
    # uint8 frames mean pixels / 255: float frames in [0, 1] give the same rewards
    np.testing.assert_allclose(model.predict(frames.astype(np.float32) / 255, actions), rewards, rtol=1e-5, atol=1e-6)
    # chunking is invisible
    chunked = ensemble(frame_chunk_size=3)
    np.testing.assert_array_equal(chunked.predict(frames, actions), rewards)
    # a shared batch (one conv for all members) equals every member seeing its own copy
    frames_t, actions_t = torch.from_numpy(frames), torch.from_numpy(actions)
    with torch.no_grad():
        shared = model.members_forward(frames_t, actions_t)
        own = model.members_forward(frames_t.expand(3, *frames_t.shape), actions_t.expand(3, -1, -1))
    torch.testing.assert_close(shared, own)


def test_grayscale_segments_are_scored_from_their_frames():
    model = ensemble(frame=(1, 50, 50))
    count, length = 4, 3

    def segments(seed, with_frames=True) -> Segments:
        rng = np.random.default_rng(seed)
        frames = random_frames((count, length, 1, 50, 50), seed) if with_frames else None
        return Segments(rng.normal(size=(count, length, 5)).astype(np.float32),
                        rng.uniform(-1, 1, (count, length, ACT)).astype(np.float32),
                        np.zeros((count, length), np.float32), np.arange(count), frames)

    pairs = SegmentPairs(segments(0), segments(1))
    probabilities = model.preference_probabilities(pairs)
    assert probabilities.shape == (3, count) and np.all((probabilities > 0) & (probabilities < 1))
    returns = model.predict_segment_returns(pairs.first.frames, pairs.first.actions)
    per_step = model.predict_members(pairs.first.frames.reshape(-1, 1, 50, 50), pairs.first.actions.reshape(-1, ACT))
    np.testing.assert_allclose(returns, per_step.reshape(3, count, length).sum(-1), rtol=1e-5)
    with pytest.raises(ConfigError, match="no frames"):
        model.preference_probabilities(SegmentPairs(segments(0, False), segments(1, False)))
    with pytest.raises(ConfigError, match="obs"):
        model.predict(random_frames((2, 3, 50, 50)), np.zeros((2, ACT), np.float32))  # RGB into a gray model


def _brightness_problem(pairs: int, seed: int, side: int = 24, length: int = 3):
    """Frames whose true reward is the brightness of their left half; oracle labels."""
    rng = np.random.default_rng(seed)

    def segment_frames() -> np.ndarray:
        frames = rng.integers(0, 100, size=(pairs, length, 1, side, side)).astype(np.uint8)
        level = rng.integers(0, 156, size=(pairs, 1, 1, 1, 1))
        frames[..., : side // 2] += level.astype(np.uint8)
        return frames

    frames_1, frames_2 = segment_frames(), segment_frames()
    act_1, act_2 = (rng.uniform(-1, 1, (pairs, length, ACT)).astype(np.float32) for _ in range(2))

    def score(frames: np.ndarray) -> np.ndarray:
        return frames[..., : side // 2].astype(np.float64).sum(axis=(1, 2, 3, 4))

    labels = (score(frames_1) > score(frames_2)).astype(np.float32)
    return frames_1, act_1, frames_2, act_2, labels


def test_trainer_keeps_frames_uint8_and_learns_a_pixel_preference():
    config = pixel_config(max_epochs=40, lr=1e-3)
    model = RewardEnsemble((1, 24, 24), ACT, config, "cpu", torch.Generator().manual_seed(0))
    trainer = PreferenceRewardTrainer(model, config, np.random.default_rng(0))
    train, held_out = _brightness_problem(60, seed=1), _brightness_problem(200, seed=2)
    seg_obs, seg_act, targets = trainer._device_arrays(*train)
    # the dataset on the device stays uint8 (N, l, C, H, W), C-contiguous: 4x less than float
    assert seg_obs.dtype == torch.uint8 and seg_obs.shape == (120, 3, 1, 24, 24) and seg_obs.is_contiguous()
    before = trainer.evaluate_accuracy(*held_out)
    trainer.train(*train, batch_size=20)
    after = trainer.evaluate_accuracy(*held_out)
    assert after > 0.85 and after > before + 0.2, (before, after)


def test_pixel_config_errors_name_the_choices():
    with pytest.raises(ConfigError, match="valid choices: state, pixels"):
        RewardModelConfig(obs="rgb")
    with pytest.raises(ConfigError, match="reward.network=saf"):
        RewardModelConfig(obs="pixels", network="base")
    with pytest.raises(ConfigError, match="square frames"):
        RewardEnsemble(24, ACT, pixel_config(), "cpu", torch.Generator().manual_seed(0))
    with pytest.raises(ConfigError, match="reward.obs=state"):
        RewardEnsemble((1, 24, 24), ACT, RewardModelConfig(network="saf"), "cpu", torch.Generator().manual_seed(0))
