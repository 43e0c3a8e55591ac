import math

import numpy as np
import pytest
import torch

from reedrl.agents import SACAgent, SACConfig, sac_update_flops
from reedrl.agents.actor import squash_log_det
from reedrl.data.transitions import TransitionBatch
from reedrl.errors import ConfigError

OBS, ACT = 5, 2
SMALL = SACConfig(hidden_units=32, hidden_layers=2, batch_size=16)


def make_agent(seed: int = 0, config: SACConfig = SMALL) -> SACAgent:
    return SACAgent(OBS, ACT, config, generator=torch.Generator().manual_seed(seed))


def make_batch(seed: int = 100, size: int = 16) -> TransitionBatch:
    g = torch.Generator().manual_seed(seed)
    return TransitionBatch(
        obs=torch.randn(size, OBS, generator=g),
        actions=torch.rand(size, ACT, generator=g) * 2 - 1,
        rewards=torch.randn(size, 1, generator=g),
        next_obs=torch.randn(size, OBS, generator=g),
        not_terminated=(torch.rand(size, 1, generator=g) > 0.2).float(),
    )


def params(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


# ---------------------------------------------------------------- acting
def test_act_shapes_and_bounds():
    agent = make_agent()
    obs = np.random.default_rng(0).normal(scale=100.0, size=(64, OBS))  # large inputs saturate tanh
    for deterministic in (True, False):
        single = agent.act(obs[0], deterministic=deterministic)
        batch = agent.act(obs, deterministic=deterministic)
        assert single.shape == (ACT,) and batch.shape == (64, ACT)
        assert np.all(np.abs(batch) <= 1.0)
    with pytest.raises(ValueError, match="obs_dim=5"):
        agent.act(np.zeros(3), deterministic=True)


def test_deterministic_act_repeatable_stochastic_not():
    agent = make_agent()
    obs = np.ones(OBS)
    assert np.array_equal(agent.act(obs, deterministic=True), agent.act(obs, deterministic=True))
    assert not np.array_equal(agent.act(obs, deterministic=False), agent.act(obs, deterministic=False))


def test_log_prob_matches_change_of_variables():
    agent = make_agent()
    obs = torch.randn(8, OBS, generator=torch.Generator().manual_seed(1))
    g = torch.Generator().manual_seed(5)
    action, log_prob = agent.actor.sample(obs, g)
    mean, log_std = agent.actor(obs)
    pre_tanh = torch.atanh(action.double().clamp(-1 + 1e-12, 1 - 1e-12))
    normal = torch.distributions.Normal(mean.double(), log_std.double().exp())
    expected = (normal.log_prob(pre_tanh) - torch.log1p(-torch.tanh(pre_tanh) ** 2)).sum(-1, keepdim=True)
    torch.testing.assert_close(log_prob.double(), expected, rtol=1e-4, atol=1e-4)
    assert torch.all(log_std >= SMALL.log_std_min) and torch.all(log_std <= SMALL.log_std_max)
    x = torch.tensor([-3.0, 0.0, 2.0], dtype=torch.float64)
    torch.testing.assert_close(squash_log_det(x), torch.log(1 - torch.tanh(x) ** 2))


# -------------------------------------------------------------- updating
def test_same_seed_gives_identical_updates_and_different_seed_does_not():
    a, b, c = make_agent(0), make_agent(0), make_agent(1)
    metrics = []
    for step in range(1, 5):
        batch = make_batch(step)
        metrics.append((a.update(batch, step), b.update(batch, step), c.update(batch, step)))
    for module in ("actor", "critic", "critic_target"):
        assert same(params(getattr(a, module)), params(getattr(b, module)))
        assert not same(params(getattr(a, module)), params(getattr(c, module)))
    assert torch.equal(a.log_alpha, b.log_alpha)
    assert all(ma == mb for ma, mb, _ in metrics)
    assert np.array_equal(a.act(np.ones(OBS), False), b.act(np.ones(OBS), False))


def test_metrics_keys_and_lazy_metrics():
    agent = make_agent()
    metrics = agent.update(make_batch(), step=1)
    assert set(metrics) == {
        "train/critic_loss", "train/q", "train/target_q", "train/actor_loss", "train/entropy",
        "train/alpha_loss", "train/alpha",
    }
    assert all(math.isfinite(v) for v in metrics.values())
    assert agent.update(make_batch(), step=2, return_metrics=False) == {}


def test_critic_loss_matches_hand_computed_target():
    agent = make_agent(config=SACConfig(hidden_units=16, hidden_layers=1, batch_size=16, actor_update_every=100))
    batch = make_batch()
    replay = torch.Generator().manual_seed(0)
    replay.set_state(agent.generator.get_state())  # the update's next-action noise
    critic_before = [p.clone() for p in agent.critic.parameters()]
    with torch.no_grad():
        next_action, next_log_prob = agent.actor.sample(batch.next_obs, replay)
        x = torch.cat([batch.next_obs, next_action], -1)
        q1, q2 = agent.critic_target(x)
        target = batch.rewards + batch.not_terminated * 0.99 * (torch.min(q1, q2) - 0.1 * next_log_prob)
        c1, c2 = agent.critic(torch.cat([batch.obs, batch.actions], -1))
        expected = ((c1 - target) ** 2).mean() + ((c2 - target) ** 2).mean()
    metrics = agent.update(batch, step=1)  # step 1: no actor (every 100), no target update (every 2)
    assert metrics["train/critic_loss"] == pytest.approx(expected.item(), rel=1e-6)
    assert "train/actor_loss" not in metrics
    assert not same(critic_before, params(agent.critic))


def test_actor_update_every_and_actor_gradients_only():
    agent = make_agent(config=SACConfig(hidden_units=32, hidden_layers=2, batch_size=16, actor_update_every=2))
    actor0 = params(agent.actor)
    agent.update(make_batch(1), step=1)
    assert same(actor0, params(agent.actor))
    critic_grads = [p.grad.clone() for p in agent.critic.parameters()]
    agent.update(make_batch(2), step=2)
    assert not same(actor0, params(agent.actor))
    # The actor loss must not leave gradients in the critic: the critic's .grad is exactly
    # what its own loss produced in this update (step 2), not the sum with the actor's.
    agent_b = make_agent(config=SACConfig(hidden_units=32, hidden_layers=2, batch_size=16, actor_update_every=1000))
    agent_b.load_state_dict(make_agent(config=agent.config).state_dict())
    agent_b.update(make_batch(1), step=1)
    agent_b.update(make_batch(2), step=3)  # critic-only update, same critic path as agent's step 2
    assert all(torch.equal(p.grad, q.grad) for p, q in zip(agent.critic.parameters(), agent_b.critic.parameters(), strict=True))
    assert not all(torch.equal(p.grad, g) for p, g in zip(agent.critic.parameters(), critic_grads, strict=True))


def test_soft_target_update_rate():
    agent = make_agent()
    target0 = params(agent.critic_target)
    agent.update(make_batch(1), step=1)  # odd step: no target update
    assert same(target0, params(agent.critic_target))
    agent.update(make_batch(2), step=2)
    tau = SMALL.tau
    for new, old, online in zip(params(agent.critic_target), target0, params(agent.critic), strict=True):
        torch.testing.assert_close(new, tau * online + (1 - tau) * old, rtol=1e-6, atol=1e-7)
        assert not torch.equal(new, old)


def test_reset_critic_keeps_actor_and_alpha():
    agent = make_agent()
    for step in range(1, 4):
        agent.update(make_batch(step), step)
    actor0, critic0, alpha0 = params(agent.actor), params(agent.critic), agent.log_alpha.detach().clone()
    actor_opt0 = agent.actor_optimizer.state_dict()
    assert len(agent.critic_optimizer.state) > 0
    agent.reset_critic()
    assert same(actor0, params(agent.actor))
    assert torch.equal(alpha0, agent.log_alpha)
    assert all(not torch.equal(a, b) for a, b in zip(critic0[::2], params(agent.critic)[::2], strict=True))  # weights
    assert same(params(agent.critic), params(agent.critic_target))
    assert len(agent.critic_optimizer.state) == 0
    assert agent.actor_optimizer.state_dict()["state"][0]["step"] == actor_opt0["state"][0]["step"]
    # the reset critic still learns with its new optimiser
    agent.update(make_batch(9), step=5)
    assert len(agent.critic_optimizer.state) > 0


def test_state_dict_roundtrip_then_identical_update():
    a = make_agent(0)
    for step in range(1, 4):
        a.update(make_batch(step), step)
    b = make_agent(7)
    b.load_state_dict(a.state_dict())
    ma, mb = a.update(make_batch(10), 4), b.update(make_batch(10), 4)
    assert ma == mb
    for module in ("actor", "critic", "critic_target"):
        assert same(params(getattr(a, module)), params(getattr(b, module)))
    assert torch.equal(a.log_alpha, b.log_alpha)


def test_learns_a_one_dimensional_bandit():
    # Constant observation, reward -(a - 0.5)^2, no bootstrapping: the greedy action is 0.5.
    config = SACConfig(hidden_units=64, hidden_layers=2, batch_size=128, actor_lr=3e-3, critic_lr=3e-3, alpha_lr=3e-3)
    agent = SACAgent(1, 1, config, generator=torch.Generator().manual_seed(0))
    data = torch.Generator().manual_seed(1)
    obs = torch.ones(128, 1)
    assert abs(agent.act(np.ones(1), deterministic=True)[0] - 0.5) > 0.2  # not solved at init
    for step in range(1, 301):
        actions = torch.rand(128, 1, generator=data) * 2 - 1
        agent.update(TransitionBatch(obs, actions, -((actions - 0.5) ** 2), obs, torch.zeros(128, 1)), step, return_metrics=False)
    assert agent.act(np.ones(1), deterministic=True)[0] == pytest.approx(0.5, abs=0.05)


# ---------------------------------------------------------------- config
def test_config_defaults_and_validation():
    config = SACConfig()
    assert (config.hidden_units, config.hidden_layers, config.batch_size) == (1024, 2, 1024)
    assert make_agent().target_entropy == -ACT
    with pytest.raises(ConfigError, match="sac.tau"):
        SACConfig(tau=0.0)
    with pytest.raises(ConfigError, match="sac.log_std_min"):
        SACConfig(log_std_min=3.0)
    with pytest.raises(ConfigError, match="sac.actor_update_every"):
        SACConfig(actor_update_every=0)
    with pytest.raises(TypeError, match="torch.Generator"):
        SACAgent(OBS, ACT, SMALL, generator=np.random.default_rng(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="TransitionBatch.rewards"):
        batch = make_batch()
        make_agent().update(TransitionBatch(batch.obs, batch.actions, batch.rewards[:, 0], batch.next_obs, batch.not_terminated), 1)


def test_update_flops_hand_computed():
    # actor widths [2, 3, 2] -> F(A) = 2 * (6 + 6) = 24, first layer 12;
    # critic widths [3, 3, 1] -> F(C) = 2 * (9 + 3) = 24, first layer 18; batch 1.
    config = SACConfig(hidden_units=3, hidden_layers=1, batch_size=1)
    target = 24 + 2 * 24
    critic = 2 * 24 + 2 * 24 + 2 * (24 - 18)
    actor = 24 + 2 * 24 + 2 * 24 + 24 + (24 - 12)
    assert sac_update_flops(2, 1, config, actor_update=False) == target + critic
    assert sac_update_flops(2, 1, config) == target + critic + actor
    assert sac_update_flops(2, 1, config, batch_size=10) == 10 * (target + critic + actor)


@pytest.mark.parametrize("actor_update", [True, False])
def test_update_flops_match_what_torch_counts_in_a_real_update(actor_update):
    """The benchmarks' roofline rests on this count: torch's own FLOP counter (every matmul of
    the forward and backward passes the update runs) must agree with it exactly."""
    from torch.utils.flop_counter import FlopCounterMode

    config = SACConfig(hidden_units=32, hidden_layers=2, batch_size=16, actor_update_every=1 if actor_update else 2)
    agent = SACAgent(OBS, ACT, config, generator=torch.Generator().manual_seed(0))
    batch = make_batch(size=16)
    with FlopCounterMode(display=False) as counter:
        agent.update(batch, 1, return_metrics=False)
    assert counter.get_total_flops() == sac_update_flops(OBS, ACT, config, actor_update=actor_update)
