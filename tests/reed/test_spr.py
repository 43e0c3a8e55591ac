import pytest
import torch

from reedrl.errors import ConfigError
from reedrl.reed import SPRHeads, contrastive_loss, distillation_loss, spr_forward
from reedrl.rewards import RewardModelConfig, make_reward_network

OBS, ACT, HIDDEN, STATE, ACTION, COMPARE = 4, 2, 32, 8, 4, 5


def _modules(seed: int = 0, members: int = 2, prediction_head: bool = True):
    g = torch.Generator().manual_seed(seed)
    config = RewardModelConfig(
        network="saf",
        ensemble_size=members,
        hidden_units=HIDDEN,
        hidden_layers=2,
        state_embed_size=STATE,
        action_embed_size=ACTION,
    )
    network = make_reward_network("saf", OBS, ACT, config, g)
    heads = SPRHeads(members, HIDDEN, STATE, COMPARE, prediction_head, g)
    return network, heads


def _batch(seed: int, n: int = 10):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, OBS, generator=g), torch.randn(n, ACT, generator=g), torch.randn(n, OBS, generator=g)


def test_heads_shapes_and_prediction_head_switch() -> None:
    _, with_head = _modules(prediction_head=True)
    _, without = _modules(prediction_head=False)
    assert with_head.predictor is not None and without.predictor is None
    assert tuple(with_head.next_state_predictor.weight.shape) == (2, HIDDEN, STATE)
    assert tuple(with_head.projector.weight.shape) == (2, STATE, COMPARE)
    assert tuple(with_head.predictor.weight.shape) == (2, COMPARE, COMPARE)


def test_spr_forward_follows_listing() -> None:
    network, heads = _modules()
    obs, actions, next_obs = _batch(1)
    pred, target = spr_forward(network, heads, obs, actions, next_obs)
    assert pred.shape == target.shape == (2, 10, COMPARE)
    assert not target.requires_grad and pred.requires_grad
    # Recompute the listing step by step with the raw layers.
    o, a, n = (x.unsqueeze(0).expand(2, -1, -1) for x in (obs, actions, next_obs))
    z_sa = network.trunk(torch.cat([network.state_encoder(o), network.action_encoder(a)], -1))
    expected_pred = heads.predictor(heads.projector(heads.next_state_predictor(z_sa)))
    expected_target = heads.projector(network.state_encoder(n))
    torch.testing.assert_close(pred, expected_pred)
    torch.testing.assert_close(target, expected_target.detach())
    # (E, N, d) inputs equal to the broadcast give the same result.
    pred3, target3 = spr_forward(network, heads, o.clone(), a.clone(), n.clone())
    torch.testing.assert_close(pred3, pred)
    torch.testing.assert_close(target3, target)


def test_heads_are_seeded_by_generator() -> None:
    _, a = _modules(seed=3)
    _, b = _modules(seed=3)
    _, c = _modules(seed=4)
    for pa, pb, pc in zip(a.parameters(), b.parameters(), c.parameters(), strict=True):
        assert torch.equal(pa, pb) and not torch.equal(pa, pc)


def test_bad_inputs_raise() -> None:
    network, heads = _modules(members=2)
    obs, actions, next_obs = _batch(1)
    with pytest.raises(ConfigError, match="members"):
        spr_forward(network, _modules(members=3)[1], obs, actions, next_obs)
    with pytest.raises(ConfigError, match="next_obs"):
        spr_forward(network, heads, obs, actions, next_obs[:4])
    with pytest.raises(ConfigError, match="obs"):
        spr_forward(network, heads, obs.expand(3, -1, -1), actions, next_obs)
    with pytest.raises(ConfigError, match="comparison_units"):
        SPRHeads(2, HIDDEN, STATE, 0, True, torch.Generator())
    with pytest.raises(TypeError, match="Generator"):
        SPRHeads(2, HIDDEN, STATE, COMPARE, True, None)  # type: ignore[arg-type]


@pytest.mark.parametrize("objective", ["distillation", "contrastive"])
def test_spr_step_trains_shared_modules_not_reward_head(objective: str) -> None:
    network, heads = _modules(prediction_head=objective == "distillation")
    before = {name: p.detach().clone() for name, p in network.named_parameters()}
    params = [*network.shared_parameters(), *heads.parameters()]
    optimizer = torch.optim.SGD(params, lr=0.1)
    pred, target = spr_forward(network, heads, *_batch(2, n=16))
    loss = distillation_loss(pred, target) if objective == "distillation" else contrastive_loss(pred, target, 0.5)
    optimizer.zero_grad()
    loss.backward()
    # The reward head is not on the SPR path at all.
    assert all(p.grad is None for p in network.head_parameters())
    optimizer.step()
    changed = {name for name, p in network.named_parameters() if not torch.equal(p, before[name])}
    for prefix in ("state_encoder.", "action_encoder.", "trunk."):
        assert any(name.startswith(prefix) for name in changed), (prefix, changed)
    assert not any(name.startswith("head.") for name in changed)
    # Every shared weight tensor moved (each member's slice, too).
    for name, p in network.named_parameters():
        if not name.startswith("head.") and name.endswith("weight"):
            assert all(not torch.equal(p[e], before[name][e]) for e in range(2)), name


def test_spr_learns_linear_dynamics() -> None:
    """s' = A s + B a: the held-out prediction aligns with the true next state's projection,
    and better than with other states' projections (so not by a collapsed encoder)."""
    g = torch.Generator().manual_seed(0)
    A = torch.linalg.qr(torch.randn(OBS, OBS, generator=g))[0] * 0.9
    B = torch.randn(OBS, ACT, generator=g) * 0.5

    def data(n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        s = torch.randn(n, OBS, generator=g)
        a = torch.rand(n, ACT, generator=g) * 2 - 1
        return s, a, s @ A.T + a @ B.T

    network, heads = _modules(seed=0, members=1)
    optimizer = torch.optim.Adam([*network.shared_parameters(), *heads.parameters()], lr=1e-3)
    held_out = data(512)

    def evaluate() -> tuple[float, float, float]:
        with torch.no_grad():
            pred, target = spr_forward(network, heads, *held_out)
            # How often the true next state's projection beats another state's (0.5 = chance).
            p, t = (torch.nn.functional.normalize(x[0], dim=-1) for x in (pred, target))
            cos = p @ t.T  # (N, N)
            beaten = (cos.diagonal().unsqueeze(1) > cos).float().sum(1) / (cos.shape[0] - 1)
            return float(distillation_loss(pred, target)), float(beaten.mean()), float(target.std(dim=1).mean())

    initial_loss, initial_rank, initial_std = evaluate()
    for _ in range(1000):
        pred, target = spr_forward(network, heads, *data(64))
        loss = distillation_loss(pred, target)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    final_loss, final_rank, final_std = evaluate()
    # loss = -cos, so 1 + loss is the gap to a perfect prediction.
    assert 1 + final_loss < 0.5 * (1 + initial_loss)
    assert -final_loss > 0.9
    assert final_rank > 0.95 and final_rank > initial_rank + 0.1
    assert final_std > 0.5 * initial_std
