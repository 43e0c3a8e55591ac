import copy

import numpy as np
import pytest
import torch

from reedrl.errors import ConfigError
from reedrl.rewards import PreferenceRewardTrainer, RewardEnsemble, RewardModelConfig

OBS, ACT, LENGTH = 6, 2, 10


def _problem(num_pairs: int, seed: int) -> tuple[np.ndarray, ...]:
    """Pairs with oracle labels for a true reward linear in the observation.

    Each segment wanders around its own random centre (like a short trajectory does), so the
    label is mostly decided by where the segment is, not by per-step noise.
    """
    rng = np.random.default_rng(seed)
    weights = np.array([1.0, -0.5, 0.8, 0.0, 0.3, -1.0])

    def segment_obs() -> np.ndarray:
        centres = rng.normal(size=(num_pairs, 1, OBS))
        return (centres + 0.3 * rng.normal(size=(num_pairs, LENGTH, OBS))).astype(np.float32)

    obs_1, obs_2 = segment_obs(), segment_obs()
    act_1, act_2 = (rng.normal(size=(num_pairs, LENGTH, ACT)).astype(np.float32) for _ in range(2))
    labels = ((obs_1 @ weights).sum(1) > (obs_2 @ weights).sum(1)).astype(np.float32)
    return obs_1, act_1, obs_2, act_2, labels


def _trainer(seed: int = 0, **overrides: object) -> PreferenceRewardTrainer:
    config = RewardModelConfig(**{"hidden_units": 64, **overrides})
    ensemble = RewardEnsemble(OBS, ACT, config, "cpu", torch.Generator().manual_seed(seed))
    return PreferenceRewardTrainer(ensemble, config, np.random.default_rng(seed))


def test_learns_a_linear_preference_problem() -> None:
    trainer = _trainer(max_epochs=30)
    train, held_out = _problem(300, seed=1), _problem(500, seed=2)
    before = trainer.evaluate_accuracy(*held_out)
    metrics = trainer.train(*train, batch_size=16)
    after = trainer.evaluate_accuracy(*held_out)
    assert set(metrics) == {"reward/loss", "reward/accuracy", "reward/epochs", "reward/num_pairs"}
    assert metrics["reward/num_pairs"] == 300
    assert after > 0.9, (before, after)
    assert after > before + 0.2


def test_stops_early_once_accuracy_exceeds_threshold() -> None:
    train = _problem(100, seed=3)
    easy = _trainer(max_epochs=50).train(*train, batch_size=32)
    assert easy["reward/accuracy"] > 0.97
    assert easy["reward/epochs"] < 50
    never = _trainer(max_epochs=4, stop_accuracy=1.0).train(*train, batch_size=32)
    assert never["reward/epochs"] == 4  # accuracy can never exceed 1.0


def test_micro_batches_give_the_same_gradient_as_the_whole_batch() -> None:
    train = _problem(24, seed=4)
    grads = []
    for micro in (24, 5):
        trainer = _trainer(seed=5, max_epochs=1, micro_batch_size=micro)
        trainer.optimizer.step = lambda: None  # keep the accumulated gradient of the one step
        metrics = trainer.train(*train, batch_size=24)
        grads.append(
            ([p.grad.clone() for p in trainer.ensemble.parameters()], metrics["reward/loss"])
        )
    (whole, loss_whole), (split, loss_split) = grads
    for a, b in zip(whole, split, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)  # float summation order differs
    assert loss_whole == pytest.approx(loss_split, rel=1e-6)


def test_each_member_gets_its_own_shuffle() -> None:
    trainer = _trainer(max_epochs=1, stop_accuracy=1.0)
    # Make the members identical: only their data order can then tell them apart.
    state = {k: v[:1].expand_as(v).clone() for k, v in trainer.ensemble.state_dict().items()}
    trainer.ensemble.load_state_dict(state)
    obs = np.random.default_rng(0).normal(size=(5, OBS)).astype(np.float32)
    act = np.zeros((5, ACT), np.float32)
    same = trainer.ensemble.predict_members(obs, act)
    np.testing.assert_array_equal(same[0], same[1])
    trainer.train(*_problem(40, seed=6), batch_size=8)
    after = trainer.ensemble.predict_members(obs, act)
    assert not np.allclose(after[0], after[1]) and not np.allclose(after[1], after[2])


def test_same_seed_same_training_and_resume_is_exact() -> None:
    train = _problem(40, seed=7)
    a, b = _trainer(seed=3, max_epochs=2), _trainer(seed=3, max_epochs=2)
    assert a.train(*train, batch_size=16) == b.train(*train, batch_size=16)
    # Checkpoint a, continue it, then restore a fresh trainer from the checkpoint and continue.
    saved_model = {k: v.clone() for k, v in a.ensemble.state_dict().items()}
    saved_trainer = copy.deepcopy(a.state_dict())  # Adam's state tensors change in place
    a.train(*train, batch_size=16)
    c = _trainer(seed=99, max_epochs=2)
    c.ensemble.load_state_dict(saved_model)
    c.load_state_dict(saved_trainer)
    c.train(*train, batch_size=16)
    for (name, pa), pc in zip(
        a.ensemble.state_dict().items(), c.ensemble.state_dict().values(), strict=True
    ):
        assert torch.equal(pa, pc), name


def test_evaluate_accuracy_matches_a_direct_count() -> None:
    trainer = _trainer()
    obs_1, act_1, obs_2, act_2, labels = _problem(50, seed=8)
    labels[:5] = 0.5  # equal labels do not count
    r1 = trainer.ensemble.predict_segment_returns(obs_1, act_1)
    r2 = trainer.ensemble.predict_segment_returns(obs_2, act_2)
    decisive = labels != 0.5
    expected = np.mean(
        [np.mean((r1[e] > r2[e])[decisive] == (labels[decisive] == 1)) for e in range(3)]
    )
    assert trainer.evaluate_accuracy(obs_1, act_1, obs_2, act_2, labels) == pytest.approx(expected)


def test_soft_equal_labels_pull_returns_together() -> None:
    obs_1, act_1, obs_2, act_2, _ = _problem(32, seed=9)
    trainer = _trainer(max_epochs=40, stop_accuracy=1.0, lr=1e-3)

    def gap() -> float:
        returns_1 = trainer.ensemble.predict_segment_returns(obs_1, act_1)
        return float(
            np.abs(returns_1 - trainer.ensemble.predict_segment_returns(obs_2, act_2)).mean()
        )

    before = gap()
    metrics = trainer.train(obs_1, act_1, obs_2, act_2, np.full(32, 0.5, np.float32), batch_size=16)
    assert np.isnan(metrics["reward/accuracy"])  # no decisive labels
    assert gap() < 0.5 * before


def test_bad_input_is_rejected() -> None:
    trainer = _trainer(batch_size=None)
    train = _problem(8, seed=10)
    with pytest.raises(ConfigError, match="batch_size"):
        trainer.train(*train)
    labels = train[4].copy()
    labels[0] = np.nan
    with pytest.raises(ConfigError, match="labels"):
        trainer.train(*train[:4], labels, batch_size=4)
    with pytest.raises(ConfigError, match="labels"):
        trainer.train(*(x[:0] for x in train), batch_size=4)
    with pytest.raises(TypeError, match="Generator"):
        PreferenceRewardTrainer(trainer.ensemble, trainer.config, None)  # type: ignore[arg-type]
