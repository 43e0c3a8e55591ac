import pytest
import torch

from reedrl.errors import ConfigError
from reedrl.reed import collapse_metrics, consecutive_cosine, embedding_std, is_collapsed
from reedrl.rewards import RewardModelConfig, make_reward_network


def _network(seed: int = 0):
    config = RewardModelConfig(network="saf", ensemble_size=2, hidden_units=16, state_embed_size=6)
    return make_reward_network("saf", 5, 2, config, torch.Generator().manual_seed(seed))


def test_embedding_std_hand_computed() -> None:
    # Columns [1, 3] (population std 1) and [0, 0] (std 0): mean 0.5.
    z = torch.tensor([[1.0, 0.0], [3.0, 0.0]])
    assert embedding_std(z) == pytest.approx(0.5)
    # Members average: a second member with std 2 and 4 -> overall mean (1+0+2+4)/4.
    z3 = torch.stack([z, torch.tensor([[0.0, 0.0], [4.0, 8.0]])])
    assert embedding_std(z3) == pytest.approx(7 / 4)
    assert embedding_std(torch.ones(1, 3)) == 0.0


def test_consecutive_cosine_hand_computed() -> None:
    z_t = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    z_next = torch.tensor([[0.0, 2.0], [2.0, 2.0]])
    assert consecutive_cosine(z_t, z_next) == pytest.approx(0.5)
    with pytest.raises(ConfigError, match="z_t"):
        consecutive_cosine(z_t, z_next[:1])


def test_constant_encoder_is_flagged_and_random_init_is_not() -> None:
    g = torch.Generator().manual_seed(1)
    obs, next_obs = torch.randn(64, 5, generator=g), torch.randn(64, 5, generator=g)
    network = _network()
    healthy = collapse_metrics(network, obs, next_obs)
    assert set(healthy) == {"reed/embedding_std", "reed/consecutive_cosine"}
    assert healthy["reed/embedding_std"] > 0.05 and not is_collapsed(healthy)
    assert healthy["reed/consecutive_cosine"] < 0.99
    with torch.no_grad():
        network.state_encoder[0].weight.zero_()
        network.state_encoder[0].bias.fill_(0.3)
    collapsed = collapse_metrics(network, obs, next_obs)
    assert collapsed["reed/embedding_std"] == pytest.approx(0.0, abs=1e-7)
    assert collapsed["reed/consecutive_cosine"] == pytest.approx(1.0, abs=1e-6)
    assert is_collapsed(collapsed)
    assert is_collapsed(healthy, std_threshold=10.0)


def test_is_collapsed_needs_the_metric() -> None:
    with pytest.raises(ConfigError, match="embedding_std"):
        is_collapsed({"reed/consecutive_cosine": 1.0})
