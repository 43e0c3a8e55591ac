import numpy as np
import pytest
import torch

from reedrl.data.segments import SegmentPairs, Segments
from reedrl.errors import ConfigError, UnknownNameError
from reedrl.rewards import REWARD_NETWORKS, RewardEnsemble, RewardModelConfig, make_reward_network
from reedrl.rewards.ensemble import row_shards, sharded_forward

OBS, ACT = 5, 2


def _ensemble(seed: int = 0, **overrides: object) -> RewardEnsemble:
    config = RewardModelConfig(hidden_units=32, **overrides)
    return RewardEnsemble(OBS, ACT, config, "cpu", torch.Generator().manual_seed(seed))


def _data(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, OBS)).astype(np.float32), rng.normal(size=(n, ACT)).astype(
        np.float32
    )


def test_defaults_follow_spec() -> None:
    c = RewardModelConfig()
    assert (c.ensemble_size, c.hidden_units, c.hidden_layers, c.lr, c.betas, c.weight_decay) == (
        3,
        256,
        3,
        3e-4,
        (0.9, 0.999),
        0.0,
    )
    assert (c.batch_size, c.max_epochs, c.stop_accuracy, c.label_margin) == (128, 50, 0.97, 0.0)


def test_architecture_is_pebble_base_net() -> None:
    ensemble = RewardEnsemble(
        OBS, ACT, RewardModelConfig(), "cpu", torch.Generator().manual_seed(0)
    )
    shapes = [tuple(p.shape) for p in ensemble.parameters()]
    assert shapes == [
        (3, OBS + ACT, 256),
        (3, 1, 256),
        (3, 256, 256),
        (3, 1, 256),
        (3, 256, 256),
        (3, 1, 256),
        (3, 256, 1),
        (3, 1, 1),
    ]
    # member 0 equals a hand-built concat -> 3 x (Linear, LeakyReLU(0.01)) -> Linear -> tanh
    obs, act = _data(7)
    x = torch.cat([torch.from_numpy(obs), torch.from_numpy(act)], dim=1)
    params = list(ensemble.parameters())
    for layer in range(3):
        x = torch.nn.functional.leaky_relu(
            x @ params[2 * layer][0] + params[2 * layer + 1][0], 0.01
        )
    expected = torch.tanh(x @ params[6][0] + params[7][0]).squeeze(-1)
    np.testing.assert_allclose(
        ensemble.predict_members(obs, act)[0], expected.detach().numpy(), rtol=1e-5, atol=1e-6
    )


def test_predict_is_member_mean_and_chunking_is_invisible() -> None:
    obs, act = _data(1000)
    small = _ensemble(predict_chunk_size=37)
    large = _ensemble(predict_chunk_size=100_000)
    with torch.no_grad():
        members = small.members_forward(torch.from_numpy(obs), torch.from_numpy(act)).numpy()
    np.testing.assert_allclose(small.predict_members(obs, act), members, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(small.predict(obs, act), members.mean(axis=0), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(
        small.predict(obs, act), large.predict(obs, act), rtol=1e-6, atol=1e-7
    )
    out = small.predict(obs, act)
    assert out.dtype == np.float32 and out.shape == (1000,) and np.all(np.abs(out) < 1)


def test_members_differ_and_see_their_own_inputs() -> None:
    ensemble = _ensemble()
    obs, act = _data(10)
    per_member = ensemble.predict_members(obs, act)
    assert not np.allclose(per_member[0], per_member[1])  # independently initialised
    stacked_obs = torch.from_numpy(np.stack([obs, obs[::-1].copy(), obs]))
    stacked_act = torch.from_numpy(np.stack([act, act[::-1].copy(), act]))
    with torch.no_grad():
        out = ensemble.members_forward(stacked_obs, stacked_act).numpy()
    np.testing.assert_allclose(out[1], per_member[1][::-1], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out[2], per_member[2], rtol=1e-5, atol=1e-6)


def test_same_generator_seed_same_ensemble_and_no_global_rng() -> None:
    torch.manual_seed(123)
    before = torch.random.get_rng_state()
    a, b, c = _ensemble(seed=7), _ensemble(seed=7), _ensemble(seed=8)
    assert torch.equal(torch.random.get_rng_state(), before)  # global stream untouched
    for (name, pa), pb, pc in zip(
        a.state_dict().items(), b.state_dict().values(), c.state_dict().values(), strict=True
    ):
        assert torch.equal(pa, pb), name
        assert not torch.equal(pa, pc), name


def test_requires_explicit_generator_and_known_network() -> None:
    with pytest.raises(TypeError, match="torch.Generator"):
        RewardEnsemble(OBS, ACT, RewardModelConfig(), "cpu", None)  # type: ignore[arg-type]
    with pytest.raises(UnknownNameError, match="base"):
        make_reward_network("nope", OBS, ACT, RewardModelConfig(), torch.Generator())
    assert "base" in REWARD_NETWORKS
    with pytest.raises(ConfigError, match="reward.stop_accuracy"):
        RewardModelConfig(stop_accuracy=1.5)
    with pytest.raises(ConfigError, match="reward.batch_size"):
        RewardModelConfig(batch_size=0)


def test_preference_probabilities_are_bradley_terry() -> None:
    ensemble = _ensemble()
    rng = np.random.default_rng(3)
    n, length = 6, 4

    def segments() -> Segments:
        return Segments(
            rng.normal(size=(n, length, OBS)).astype(np.float32),
            rng.normal(size=(n, length, ACT)).astype(np.float32),
            np.zeros((n, length), np.float32),
            np.zeros(n, np.int64),
        )

    pairs = SegmentPairs(segments(), segments())
    probs = ensemble.preference_probabilities(pairs)
    r1 = (
        ensemble.predict_members(
            pairs.first.obs.reshape(-1, OBS), pairs.first.actions.reshape(-1, ACT)
        )
        .reshape(3, n, length)
        .sum(-1)
    )
    r2 = (
        ensemble.predict_members(
            pairs.second.obs.reshape(-1, OBS), pairs.second.actions.reshape(-1, ACT)
        )
        .reshape(3, n, length)
        .sum(-1)
    )
    assert probs.shape == (3, n)
    np.testing.assert_allclose(probs, np.exp(r1) / (np.exp(r1) + np.exp(r2)), rtol=1e-5)
    swapped = ensemble.preference_probabilities(SegmentPairs(pairs.second, pairs.first))
    np.testing.assert_allclose(probs + swapped, 1.0, rtol=1e-6)


def test_state_dict_roundtrip() -> None:
    a, b = _ensemble(seed=1), _ensemble(seed=2)
    obs, act = _data(20)
    b.load_state_dict(a.state_dict())
    np.testing.assert_array_equal(a.predict(obs, act), b.predict(obs, act))


def test_bad_shapes_raise_config_error() -> None:
    ensemble = _ensemble()
    with pytest.raises(ConfigError, match="obs"):
        ensemble.predict(np.zeros((3, OBS + 1), np.float32), np.zeros((3, ACT), np.float32))


def test_row_sharded_forward_matches_plain_forward_and_gradients() -> None:
    ensemble = _ensemble(seed=4)
    mlp = ensemble.network.mlp
    x = torch.randn(3, 512, OBS + ACT, generator=torch.Generator().manual_seed(0))
    plain = mlp(x)
    plain.sum().backward()
    plain_grads = [p.grad.clone() for p in mlp.parameters()]
    mlp.zero_grad()
    sharded = sharded_forward(mlp.layers, x, shards=4)
    sharded.sum().backward()
    torch.testing.assert_close(sharded, plain, rtol=1e-5, atol=1e-6)
    for a, b in zip(plain_grads, (p.grad for p in mlp.parameters()), strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5)


def test_row_shards_balance_members_over_threads(monkeypatch: pytest.MonkeyPatch) -> None:
    cpu = torch.device("cpu")
    monkeypatch.setattr(torch, "get_num_threads", lambda: 2)
    assert row_shards(3, 1600, cpu) == 2  # 6 products split evenly over 2 threads
    assert row_shards(2, 1600, cpu) == 1  # already even
    assert row_shards(3, 1601, cpu) == 1  # rows must split evenly
    assert row_shards(3, 200, cpu) == 1  # too few rows to be worth it
    assert row_shards(3, 1600, torch.device("meta")) == 1  # accelerators: never
    monkeypatch.setattr(torch, "get_num_threads", lambda: 1)
    assert row_shards(3, 1600, cpu) == 1
