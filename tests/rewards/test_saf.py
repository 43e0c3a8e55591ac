import numpy as np
import pytest
import torch

from reedrl.errors import ConfigError
from reedrl.nn import EnsembleLinear
from reedrl.rewards import REWARD_NETWORKS, RewardEnsemble, RewardModelConfig, make_reward_network
from reedrl.rewards.ensemble import sharded_forward
from reedrl.rewards.saf import SAFRewardNetwork

OBS, ACT = 5, 2


def _config(**overrides: object) -> RewardModelConfig:
    base: dict[str, object] = {"network": "saf", "hidden_units": 32}
    base.update(overrides)
    return RewardModelConfig(**base)  # type: ignore[arg-type]


def _network(seed: int = 0, **overrides: object) -> SAFRewardNetwork:
    network = make_reward_network("saf", OBS, ACT, _config(**overrides), torch.Generator().manual_seed(seed))
    assert isinstance(network, SAFRewardNetwork)
    return network


def _inputs(seed: int, members: int = 3, n: int = 7) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(members, n, OBS, generator=g), torch.randn(members, n, ACT, generator=g)


def test_defaults_and_registry() -> None:
    config = RewardModelConfig()
    assert (config.state_embed_size, config.action_embed_size) == (20, 10)  # paper table, walker
    assert "saf" in REWARD_NETWORKS
    for field in ("state_embed_size", "action_embed_size"):
        with pytest.raises(ConfigError, match=field):
            RewardModelConfig(**{field: 0})


def test_architecture_follows_paper_listing() -> None:
    network = _network(hidden_layers=3, state_embed_size=20, action_embed_size=10)
    shapes = [tuple(m.weight.shape) for m in network.modules() if isinstance(m, EnsembleLinear)]
    assert shapes == [(3, OBS, 20), (3, ACT, 10), (3, 30, 32), (3, 32, 32), (3, 32, 32), (3, 32, 1)]
    activations = [m for m in network.modules() if isinstance(m, torch.nn.LeakyReLU)]
    assert len(activations) == 5 and all(m.negative_slope == 0.01 for m in activations)


def test_forward_equals_explicit_computation() -> None:
    network = _network(hidden_layers=2)
    obs, actions = _inputs(1)

    def layer(m: EnsembleLinear, x: torch.Tensor) -> torch.Tensor:
        return torch.einsum("eni,eio->eno", x, m.weight) + m.bias

    def leaky(x: torch.Tensor) -> torch.Tensor:
        return torch.where(x > 0, x, 0.01 * x)

    z_s = leaky(layer(network.state_encoder[0], obs))
    z_a = leaky(layer(network.action_encoder[0], actions))
    h = torch.cat([z_s, z_a], -1)
    for m in network.trunk:
        if isinstance(m, EnsembleLinear):
            h = leaky(layer(m, h))
    expected = torch.tanh(layer(network.head, h)).squeeze(-1)
    torch.testing.assert_close(network.encode_state(obs), z_s)
    torch.testing.assert_close(network.encode_action(actions), z_a)
    torch.testing.assert_close(network.state_action(obs, actions), h)
    out = network(obs, actions)
    assert out.shape == (3, 7)
    torch.testing.assert_close(out, expected)
    # Member e depends only on slice e.
    obs2 = obs.clone()
    obs2[1] += 1.0
    changed = network(obs2, actions)
    torch.testing.assert_close(changed[[0, 2]], out[[0, 2]])
    assert not torch.allclose(changed[1], out[1])


def test_sharded_trunk_equals_plain() -> None:
    network = _network()
    obs, actions = _inputs(2, n=8)
    fused = torch.cat([network.encode_state(obs), network.encode_action(actions)], -1)
    torch.testing.assert_close(sharded_forward(network.trunk, fused, 4), network.trunk(fused))


def test_parameter_groups_partition_the_network() -> None:
    network = _network()
    shared = {id(p) for p in network.shared_parameters()}
    head = {id(p) for p in network.head_parameters()}
    every = {id(p) for p in network.parameters()}
    assert shared.isdisjoint(head) and shared | head == every
    assert head == {id(network.head.weight), id(network.head.bias)}
    assert {id(p) for p in network.state_encoder.parameters()} <= shared


def test_reward_ensemble_with_saf() -> None:
    config = _config()
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(9, OBS)).astype(np.float32)
    actions = rng.normal(size=(9, ACT)).astype(np.float32)
    a = RewardEnsemble(OBS, ACT, config, "cpu", torch.Generator().manual_seed(5))
    b = RewardEnsemble(OBS, ACT, config, "cpu", torch.Generator().manual_seed(5))
    c = RewardEnsemble(OBS, ACT, config, "cpu", torch.Generator().manual_seed(6))
    assert isinstance(a.network, SAFRewardNetwork)
    mean, members = a.predict(obs, actions), a.predict_members(obs, actions)
    assert mean.shape == (9,) and members.shape == (3, 9)
    np.testing.assert_allclose(mean, members.mean(axis=0), rtol=1e-5, atol=1e-6)
    assert np.all(np.abs(members) < 1)
    np.testing.assert_array_equal(members, b.predict_members(obs, actions))
    assert not np.allclose(members, c.predict_members(obs, actions))
    # Members are initialised independently.
    assert not np.allclose(members[0], members[1])


def test_reset_parameters_reads_only_the_generator() -> None:
    network = _network(seed=0)
    state = torch.random.get_rng_state()
    network.reset_parameters(torch.Generator().manual_seed(9))
    assert torch.equal(torch.random.get_rng_state(), state)
    other = _network(seed=9)
    for p, q in zip(network.parameters(), other.parameters(), strict=True):
        assert torch.equal(p, q)


def test_image_state_encoder_plugs_in() -> None:
    from reedrl.nn.conv import EnsembleConvEncoder

    config = _config(ensemble_size=2, state_embed_size=6, hidden_layers=1)

    def build(seed: int) -> SAFRewardNetwork:
        g = torch.Generator().manual_seed(seed)
        encoder = EnsembleConvEncoder(2, 1, 4, 6, image_size=22, generator=g)
        network = SAFRewardNetwork(OBS, ACT, config, state_encoder=encoder)
        network.reset_parameters(torch.Generator().manual_seed(seed))
        return network

    g = torch.Generator().manual_seed(0)
    frames = torch.rand(2, 5, 1, 22, 22, generator=g)
    actions = torch.randn(2, 5, ACT, generator=g)
    a, b = build(3), build(3)
    assert a.encode_state(frames).shape == (2, 5, 6)
    assert a.state_action(frames, actions).shape == (2, 5, 32)
    torch.testing.assert_close(a(frames, actions), b(frames, actions), rtol=0, atol=0)
    assert {id(p) for p in a.state_encoder.parameters()} <= {id(p) for p in a.shared_parameters()}
