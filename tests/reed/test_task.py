"""The REED schedule as the loop runs it: trains shared modules from the buffer, logs diagnostics."""

import numpy as np
import pytest
import torch

from reedrl.algorithms.hooks import SessionContext
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.replay import ReplayBuffer
from reedrl.reed.config import REEDConfig
from reedrl.reed.task import REEDHook
from reedrl.rewards import PreferenceRewardTrainer, RewardEnsemble, RewardModelConfig

OBS, ACT = 4, 2


def linear_system_buffer(steps: int = 600, episode_length: int = 100, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    a = np.linalg.qr(rng.standard_normal((OBS, OBS)))[0].astype(np.float32) * 0.95
    b = rng.standard_normal((OBS, ACT)).astype(np.float32) * 0.3
    buffer = ReplayBuffer(OBS, ACT, capacity=steps)
    obs = rng.standard_normal(OBS).astype(np.float32)
    for t in range(steps):
        action = rng.uniform(-1, 1, ACT).astype(np.float32)
        next_obs = a @ obs + b @ action
        end = (t + 1) % episode_length == 0
        buffer.add(obs, action, 0.0, 0.0, next_obs, False, end)
        obs = rng.standard_normal(OBS).astype(np.float32) if end else next_obs
    return buffer


def make_hook(objective: str, **overrides) -> tuple[REEDHook, RewardEnsemble]:
    reward_config = RewardModelConfig(network="saf", hidden_units=32, state_embed_size=6, action_embed_size=3)
    generator = torch.Generator().manual_seed(0)
    ensemble = RewardEnsemble(OBS, ACT, reward_config, device="cpu", generator=generator)
    config = REEDConfig(**{"epochs": 3, "batch_size": 64, "optimizer": "adam", "lr": 1e-3, "comparison_units": 4, **overrides})
    return REEDHook(config, objective, ensemble, torch.Generator().manual_seed(1)), ensemble


def context(buffer: ReplayBuffer, ensemble: RewardEnsemble, session: int = 0) -> SessionContext:
    return SessionContext(0, session, buffer, ensemble, PreferenceDataset.in_memory(OBS, ACT, 5), np.random.default_rng(session))


def snapshot(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {name: p.detach().clone() for name, p in module.named_parameters()}


@pytest.mark.parametrize("objective", ["distillation", "contrastive"])
def test_reed_update_trains_shared_modules_only_and_reports_diagnostics(objective):
    hook, ensemble = make_hook(objective)
    buffer = linear_system_buffer()
    head_before = [p.detach().clone() for p in ensemble.network.head_parameters()]
    shared_before = [p.detach().clone() for p in ensemble.network.shared_parameters()]
    metrics = hook.before_reward_update(context(buffer, ensemble))
    assert all(torch.equal(a, b) for a, b in zip(head_before, ensemble.network.head_parameters(), strict=True))
    assert all(not torch.equal(a, b) for a, b in zip(shared_before, ensemble.network.shared_parameters(), strict=True))
    assert metrics["reed/transitions"] == 600
    from reedrl.reed.sources import held_out

    train = int((~held_out(np.arange(600), 0.2)).sum())
    assert metrics["reed/steps"] == 3 * (train // 64 + (train % 64 >= 2))
    for key in ("reed/holdout_loss", "reed/embedding_std", "reed/consecutive_cosine", "reed/train_loss"):
        assert np.isfinite(metrics[key]), key


@pytest.mark.parametrize("objective", ["distillation", "contrastive"])
def test_held_out_consistency_improves_over_updates(objective):
    """Generalisation, not memorisation: the held-out rows are never trained on (next test)."""
    hook, ensemble = make_hook(objective, epochs=5)
    buffer = linear_system_buffer(steps=1000)
    first = hook.before_reward_update(context(buffer, ensemble, 0))
    for session in range(1, 4):
        last = hook.before_reward_update(context(buffer, ensemble, session))
    if objective == "distillation":
        assert last["reed/holdout_loss"] < first["reed/holdout_loss"] - 0.05 and last["reed/holdout_loss"] < -0.8
    assert last["reed/holdout_top1"] > first["reed/holdout_top1"] + 0.1
    assert last["reed/holdout_top1"] > 10 / 64  # ten times chance (1/64 at batch 64)


class RecordingSource:
    """Delegates to a task's source; records the rows each epoch trains on and the rows the
    hook scores (the held-out evaluation reads ``rows`` directly)."""

    def __init__(self, inner, trained: set, scored: list) -> None:
        self.inner, self.trained, self.scored = inner, trained, scored
        self.buffer_rows = getattr(inner, "buffer_rows", None)

    def __len__(self):
        return len(self.inner)

    def epoch(self, order):
        self.trained.update(int(i) for i in order)
        return self.inner.epoch(order)

    def batch(self, epoch, start, stop):
        return self.inner.batch(epoch, start, stop)

    def rows(self, rows):
        self.scored.append(np.asarray(rows).copy())
        return self.inner.rows(rows)


@pytest.mark.parametrize("objective", ["distillation", "contrastive"])
def test_held_out_rows_are_never_trained_on_and_scored_in_training_size_batches(objective):
    hook, ensemble = make_hook(objective, batch_size=16)
    buffer = linear_system_buffer(steps=1000)
    trained, scored = set(), []
    make_source = hook.task.source
    hook.task.source = lambda buf, device: RecordingSource(make_source(buf, device), trained, scored)
    for session in range(3):  # same buffer: source positions name the same transitions each time
        hook.before_reward_update(context(buffer, ensemble, session))
    held = set(int(i) for batch in scored for i in batch)
    assert 0.15 < len(held) / 1000 < 0.25  # reed.holdout_fraction = 0.2
    assert not held & trained
    assert len(trained) + len(held) == 1000
    assert max(len(batch) for batch in scored) == 16  # training-size batches, not one big one


def test_held_out_split_is_a_fixed_function_of_the_buffer_row():
    from reedrl.reed.sources import held_out

    rows = np.arange(100_000)
    mask = held_out(rows, 0.2)
    assert abs(mask.mean() - 0.2) < 0.005
    assert abs(mask[:1000].mean() - 0.2) < 0.04  # any contiguous range, not only the whole
    assert np.array_equal(held_out(rows[500:900], 0.2), mask[500:900])
    assert not held_out(rows, 0.0).any()
    assert np.array_equal(held_out(rows, 0.2, block=1), mask)  # the default is the per-row split


def test_a_held_out_block_is_held_out_whole():
    from reedrl.reed.sources import held_out

    rows = np.arange(200 * 1000)
    mask = held_out(rows, 0.2, block=1000).reshape(200, 1000)  # 200 walker episodes
    whole = mask.all(axis=1)
    assert np.array_equal(whole, mask.any(axis=1))  # every episode all in or all out
    assert 0.12 < whole.mean() < 0.28
    assert np.array_equal(held_out(np.arange(200), 0.2), whole)  # block b is split as row b is
    with pytest.raises(ValueError, match="block must be a positive integer"):
        held_out(rows, 0.2, block=0)


def test_top1_accuracy_is_batch_size_free_at_chance_and_one_when_exact():
    from reedrl.reed.losses import top1_accuracy

    generator = torch.Generator().manual_seed(0)
    for n in (12, 128, 1024):
        pred = torch.randn(3, n, 5, generator=generator)
        assert top1_accuracy(pred, pred * 2.0) == 1.0  # cosine: scale-free
        assert top1_accuracy(torch.ones(3, n, 5), pred) == pytest.approx(1 / n)  # collapsed: chance


def test_every_nth_update_and_frozen_encoder():
    hook, ensemble = make_hook("contrastive", every_n_updates=2, freeze_encoder=True)
    buffer = linear_system_buffer()
    assert hook.before_reward_update(context(buffer, ensemble, 0))  # update 1 runs
    assert all(not p.requires_grad for p in ensemble.network.shared_parameters())
    shared = [p.detach().clone() for p in ensemble.network.shared_parameters()]
    assert hook.before_reward_update(context(buffer, ensemble, 1)) == {}  # update 2 skipped
    # preference training leaves the frozen encoder alone but trains the head
    trainer = PreferenceRewardTrainer(ensemble, ensemble.config, rng=np.random.default_rng(0))
    segments = buffer.sample_segments(40, 5, np.random.default_rng(0))
    head = [p.detach().clone() for p in ensemble.network.head_parameters()]
    trainer.train(segments.obs[:20], segments.actions[:20], segments.obs[20:], segments.actions[20:],
                  np.ones(20, np.float32), batch_size=10)
    assert all(torch.equal(a, b) for a, b in zip(shared, ensemble.network.shared_parameters(), strict=True))
    assert any(not torch.equal(a, b) for a, b in zip(head, ensemble.network.head_parameters(), strict=True))
    assert hook.before_reward_update(context(buffer, ensemble, 2))  # update 3 runs, trains the encoder again
    assert any(not torch.equal(a, b) for a, b in zip(shared, ensemble.network.shared_parameters(), strict=True))


def test_state_dict_roundtrip_continues_identically():
    hook_a, ensemble_a = make_hook("contrastive")
    buffer = linear_system_buffer()
    hook_a.before_reward_update(context(buffer, ensemble_a, 0))
    hook_b, ensemble_b = make_hook("contrastive")
    ensemble_b.load_state_dict(ensemble_a.state_dict())
    hook_b.load_state_dict(hook_a.state_dict())
    a = hook_a.before_reward_update(context(buffer, ensemble_a, 1))
    b = hook_b.before_reward_update(context(buffer, ensemble_b, 1))
    assert a["reed/holdout_loss"] == b["reed/holdout_loss"]


# ---------------------------------------------------------------------- image observations
from reedrl.reed.spr import ImageSPRHeads  # noqa: E402
from tests.reed.pixel_fixtures import frame_buffer, pixel_ensemble  # noqa: E402


def pixel_hook(objective: str, **overrides) -> tuple[REEDHook, RewardEnsemble]:
    ensemble = pixel_ensemble()
    config = REEDConfig(**{"epochs": 2, "batch_size": 32, "optimizer": "adam", "lr": 1e-3, "comparison_units": 8,
                           "comparison_hidden": 16, **overrides})
    return REEDHook(config, objective, ensemble, torch.Generator().manual_seed(1)), ensemble


def pixel_context(buffer: ReplayBuffer, ensemble: RewardEnsemble, session: int = 0) -> SessionContext:
    return SessionContext(0, session, buffer, ensemble, PreferenceDataset.in_memory(2, 2, 5), np.random.default_rng(session))


@pytest.mark.parametrize("objective", ["distillation", "contrastive"])
def test_reed_on_frames_pairs_frame_t_with_frame_t_plus_k_and_trains_shared_modules(objective):
    hook, ensemble = pixel_hook(objective, k=5)
    assert isinstance(hook.heads, ImageSPRHeads)
    buffer = frame_buffer()  # 4 episodes of 60 steps, the last one still running
    index, target = buffer.future_pairs(5)
    source = hook.task.source(buffer, torch.device("cpu"))
    # the newest transition's next frame is not stored yet: its pair is left out
    assert len(source) == len(index) - 1 == 4 * 56 + (10 - 4) - 1
    frames, actions, next_frames = source.rows(np.arange(len(source)))
    assert frames.dtype == torch.uint8 and frames.shape == (len(source), 1, 24, 24)  # uint8 until the encoder
    t = frames[:, 0, 0, 0].long()
    np.testing.assert_array_equal(next_frames[:, 0, 0, 0].long(), (t + 5) % 256)  # frame_{t+k}
    np.testing.assert_array_equal(actions.numpy(), buffer.actions[index[:-1]])

    head = [p.detach().clone() for p in ensemble.network.head_parameters()]
    shared = [p.detach().clone() for p in ensemble.network.shared_parameters()]
    metrics = hook.before_reward_update(pixel_context(buffer, ensemble))
    assert all(torch.equal(a, b) for a, b in zip(head, ensemble.network.head_parameters(), strict=True))
    assert all(not torch.equal(a, b) for a, b in zip(shared, ensemble.network.shared_parameters(), strict=True))
    assert metrics["reed/transitions"] == len(source)
    for key in ("reed/holdout_loss", "reed/embedding_std", "reed/consecutive_cosine", "reed/train_loss"):
        assert np.isfinite(metrics[key]), key


def test_reed_on_frames_improves_its_held_out_consistency():
    hook, ensemble = pixel_hook("distillation", epochs=3, k=1)
    buffer = frame_buffer(end_with_episode=True)
    first = hook.before_reward_update(pixel_context(buffer, ensemble, 0))["reed/holdout_loss"]
    for session in range(1, 3):
        last = hook.before_reward_update(pixel_context(buffer, ensemble, session))["reed/holdout_loss"]
    assert last < first - 0.05, (first, last)


def test_with_a_holdout_block_of_an_episode_no_step_of_a_held_out_episode_is_trained_on():
    hook, ensemble = make_hook("contrastive", batch_size=16, holdout_block=100)
    buffer = linear_system_buffer(steps=1000, episode_length=100)  # 10 episodes of 100 rows
    trained, scored, sources = set(), [], []
    make_source = hook.task.source

    def recording(buf, device):
        sources.append(RecordingSource(make_source(buf, device), trained, scored))
        return sources[-1]

    hook.task.source = recording
    hook.before_reward_update(context(buffer, ensemble))
    rows = sources[0].buffer_rows
    held_episodes = {int(rows[i]) // 100 for batch in scored for i in batch}
    trained_episodes = {int(rows[i]) // 100 for i in trained}
    assert held_episodes == {2, 4, 6}  # the hash of blocks 0-9 at 0.2 (test above): whole episodes
    assert trained_episodes == set(range(10)) - held_episodes
