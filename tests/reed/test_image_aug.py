"""The image-augmentation SSL ablation: heads, forward pass, and its run on REED's schedule."""

import numpy as np
import pytest
import torch

from reedrl.algorithms.hooks import SessionContext
from reedrl.data.preferences import PreferenceDataset
from reedrl.errors import ConfigError
from reedrl.reed.config import REEDConfig
from reedrl.reed.image_aug import ImageAugHeads, image_aug_forward
from reedrl.reed.task import REEDHook
from reedrl.rewards import RewardEnsemble, RewardModelConfig
from tests.reed.pixel_fixtures import frame_buffer, pixel_ensemble


def make_hook(objective: str, seed: int = 1, **overrides) -> tuple[REEDHook, RewardEnsemble]:
    ensemble = pixel_ensemble()
    config = REEDConfig(**{"epochs": 2, "batch_size": 32, "optimizer": "adam", "lr": 1e-3, "comparison_units": 8,
                           "comparison_hidden": 16, **overrides})
    return REEDHook(config, objective, ensemble, torch.Generator().manual_seed(seed), task="image-aug"), ensemble


def context(buffer, ensemble, session: int = 0) -> SessionContext:
    return SessionContext(0, session, buffer, ensemble, PreferenceDataset.in_memory(2, 2, 5), np.random.default_rng(session))


def test_heads_and_forward_shapes_and_the_target_carries_no_gradient():
    ensemble = pixel_ensemble()
    heads = ImageAugHeads(3, 6, prediction_head=True, generator=torch.Generator().manual_seed(0),
                          comparison_units=8, comparison_hidden=16)
    frames = torch.rand(10, 1, 24, 24, generator=torch.Generator().manual_seed(1))
    pred, target = image_aug_forward(ensemble.network, heads, frames, frames.flip(-1))
    assert pred.shape == target.shape == (3, 10, 8)
    assert pred.requires_grad and not target.requires_grad
    assert ImageAugHeads(3, 6, False, torch.Generator().manual_seed(0)).predictor is None
    with pytest.raises(ConfigError, match="equal"):
        image_aug_forward(ensemble.network, heads, frames, frames[:5])


@pytest.mark.parametrize("objective", ["distillation", "contrastive"])
def test_trains_only_the_shared_state_encoder_and_its_heads(objective):
    hook, ensemble = make_hook(objective)
    network = ensemble.network
    buffer = frame_buffer()
    encoder = [p.detach().clone() for p in network.state_encoder.parameters()]
    others = {n: p.detach().clone() for n, p in network.named_parameters() if not n.startswith("state_encoder.")}
    assert others  # action encoder, trunk and reward head
    metrics = hook.before_reward_update(context(buffer, ensemble))
    assert all(not torch.equal(a, b) for a, b in zip(encoder, network.state_encoder.parameters(), strict=True))
    assert all(torch.equal(p, others[n]) for n, p in network.named_parameters() if n in others)
    assert metrics["image_aug/transitions"] == len(buffer)  # every stored frame, no future pairs needed
    for key in ("image_aug/train_loss", "image_aug/holdout_loss", "image_aug/embedding_std"):
        assert np.isfinite(metrics[key]), key
    assert not any(key.startswith("reed/") for key in metrics)


def test_training_lowers_the_held_out_loss():
    hook, ensemble = make_hook("distillation", epochs=3, augmentation="strong")
    buffer = frame_buffer()
    first = hook.before_reward_update(context(buffer, ensemble, 0))["image_aug/holdout_loss"]
    for session in range(1, 3):
        last = hook.before_reward_update(context(buffer, ensemble, session))["image_aug/holdout_loss"]
    assert last < first - 0.05, (first, last)


def test_state_dict_keeps_the_augmentation_stream():
    buffer = frame_buffer()
    hook_a, ensemble_a = make_hook("contrastive")
    hook_a.before_reward_update(context(buffer, ensemble_a, 0))
    hook_b, ensemble_b = make_hook("contrastive", seed=7)  # other heads, other stream
    ensemble_b.load_state_dict(ensemble_a.state_dict())
    hook_b.load_state_dict(hook_a.state_dict())
    a = hook_a.before_reward_update(context(buffer, ensemble_a, 1))
    b = hook_b.before_reward_update(context(buffer, ensemble_b, 1))
    assert a["image_aug/holdout_loss"] == b["image_aug/holdout_loss"]


def test_augmenting_the_online_view_too_changes_the_task():
    buffer = frame_buffer()
    results = []
    for both in (False, True):
        hook, ensemble = make_hook("distillation", augment_online=both, augmentation="strong")
        results.append(hook.before_reward_update(context(buffer, ensemble))["image_aug/train_loss"])
    assert results[0] != results[1]


def test_needs_a_pixel_reward_model():
    ensemble = RewardEnsemble(4, 2, RewardModelConfig(network="saf"), "cpu", torch.Generator().manual_seed(0))
    with pytest.raises(ConfigError, match="reward.obs=pixels"):
        REEDHook(REEDConfig(), "distillation", ensemble, torch.Generator().manual_seed(0), task="image-aug")
    with pytest.raises(ConfigError, match="reed.augmentation"):
        REEDConfig(augmentation="medium")
