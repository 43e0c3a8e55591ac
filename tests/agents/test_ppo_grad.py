"""The hand-written PPO gradient (the fast path) against ppo_loss + autograd (the reference)."""

import dataclasses

import numpy as np
import pytest
import torch

from reedrl.agents import PPOAgent, PPOConfig, PPORollout
from reedrl.agents.ppo import ppo_loss
from reedrl.agents.ppo_grad import AnalyticPPOGradient
from reedrl.nn import optim

OBS, ACT = 5, 3
CONFIG = PPOConfig(hidden_units=32, hidden_layers=3, batch_size=16, n_epochs=3, learning_rate=1e-3)



def make_agent(config: PPOConfig = CONFIG, seed: int = 0) -> PPOAgent:
    agent = PPOAgent(OBS, ACT, config, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():  # off the initial point: a policy head of gain 0.01 hides its gradient's errors
        generator = torch.Generator().manual_seed(seed + 1)
        for p in agent.policy.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=generator))
    return agent


def make_batch(agent: PPOAgent, batch: int, seed: int = 7, spread: float = 0.5):
    """Actions near the policy's and old log-probs off by up to ``spread``: ratios both inside
    and outside a clip of 0.2."""
    generator = torch.Generator().manual_seed(seed)
    obs = torch.randn(batch, OBS, generator=generator)
    with torch.no_grad():
        mean, std, _ = agent.policy.distribution(obs)
        raw = mean + std * torch.randn(batch, ACT, generator=generator)
        log_prob = agent.policy.evaluate(obs, raw)[0]
    old = log_prob + spread * (2 * torch.rand(batch, generator=generator) - 1)
    advantages = torch.randn(batch, generator=generator)
    returns = torch.randn(batch, generator=generator)
    return obs, raw, old, advantages, returns


def reference(agent: PPOAgent, batch, clip: float, coefs: dict):
    loss, metrics = ppo_loss(agent.policy, *batch, clip, **coefs)
    agent.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    return loss.detach(), metrics, [p.grad.clone() for p in agent.policy.parameters()]


@pytest.mark.parametrize("batch_size", [1, 2, 16, 128])
@pytest.mark.parametrize("coefs", [
    {"vf_coef": 0.5, "ent_coef": 0.0, "normalize_advantage": True},
    {"vf_coef": 1.3, "ent_coef": 0.01, "normalize_advantage": True},
    {"vf_coef": 0.5, "ent_coef": 0.2, "normalize_advantage": False},
])
def test_loss_metrics_and_gradient_equal_autograd(batch_size, coefs):
    agent = make_agent()
    batch = make_batch(agent, batch_size)
    clip = 0.2
    loss, metrics, grads = reference(agent, batch, clip, coefs)
    analytic = AnalyticPPOGradient(agent.policy)
    fast_loss, fast_metrics = analytic.loss_and_grad(*batch, clip, **coefs)
    torch.testing.assert_close(fast_loss, loss, rtol=1e-5, atol=1e-6)
    assert fast_metrics.keys() == metrics.keys()
    for name in metrics:
        torch.testing.assert_close(fast_metrics[name], metrics[name], rtol=1e-5, atol=1e-6, msg=name)
    for (name, p), expected in zip(agent.policy.named_parameters(), grads, strict=True):
        assert p.grad is analytic.grads[id(p)]
        scale = expected.abs().max().item()
        assert scale > 0, f"{name}: no gradient to compare"
        torch.testing.assert_close(p.grad, expected, rtol=1e-4, atol=1e-5 * scale, msg=name)


def test_the_batch_has_ratios_on_both_sides_of_the_clip():
    """The equality test above means something for the clipped branch only if it is taken."""
    agent = make_agent()
    batch = make_batch(agent, 128)
    _, metrics = AnalyticPPOGradient(agent.policy).loss_and_grad(
        *batch, 0.2, vf_coef=0.5, ent_coef=0.0, normalize_advantage=True)
    assert 0.2 < metrics["train/clip_fraction"].item() < 0.8


def test_a_wrong_term_fails_the_comparison():
    """The comparison can fail: with the value loss's weight changed only on the fast side, the
    value trunk's gradient differs."""
    agent = make_agent()
    batch = make_batch(agent, 16)
    coefs = {"vf_coef": 0.5, "ent_coef": 0.0, "normalize_advantage": True}
    _, _, grads = reference(agent, batch, 0.2, coefs)
    analytic = AnalyticPPOGradient(agent.policy)
    analytic.loss_and_grad(*batch, 0.2, **{**coefs, "vf_coef": 0.6})
    value_layer = agent.policy.trunks[0].weight
    index = [p is value_layer for p in agent.policy.parameters()].index(True)
    assert not torch.allclose(value_layer.grad[1], grads[index][1], rtol=1e-3)
    torch.testing.assert_close(value_layer.grad[0], grads[index][0], rtol=1e-4, atol=1e-7)  # the policy member is unchanged


@pytest.mark.parametrize("max_norm", [1e-3, 1e3])
def test_clip_equals_torch(max_norm):
    agent = make_agent()
    batch = make_batch(agent, 32)
    coefs = {"vf_coef": 0.5, "ent_coef": 0.0, "normalize_advantage": True}
    reference(agent, batch, 0.2, coefs)
    params = list(agent.policy.parameters())
    norm = optim.clip_grad_norm_(params, max_norm)
    expected = [p.grad.clone() for p in params]
    analytic = AnalyticPPOGradient(agent.policy)
    analytic.loss_and_grad(*batch, 0.2, **coefs)
    torch.testing.assert_close(analytic.clip_grad_norm_(max_norm), norm, rtol=1e-5, atol=0)
    for p, e in zip(params, expected, strict=True):
        torch.testing.assert_close(p.grad, e, rtol=1e-4, atol=1e-6 * max(e.abs().max().item(), 1e-12))


def rollout(agent: PPOAgent, steps: int = 10, envs: int = 5) -> PPORollout:
    rng = np.random.default_rng(3)
    obs = rng.normal(size=(steps, envs, OBS)).astype(np.float32)
    acted = [agent.act(obs[t]) for t in range(steps)]
    return PPORollout(
        obs=obs, raw_actions=np.stack([a.raw_actions for a in acted]), log_probs=np.stack([a.log_probs for a in acted]),
        advantages=rng.normal(size=(steps, envs)).astype(np.float32), returns=rng.normal(size=(steps, envs)).astype(np.float32),
        values=np.stack([a.values for a in acted]),
    )


def test_updates_equal_autograd_and_survive_zero_grad_and_reload():
    """Whole updates (3 epochs of 50 samples in minibatches of 16: a last one of 2) on the two
    paths, from equal agents: equal parameters and metrics after each, also after a
    ``zero_grad(set_to_none=True)`` by someone else and a state-dict round trip."""
    fast, slow = make_agent(), make_agent(dataclasses.replace(CONFIG, gradient="autograd"))
    assert fast._analytic is not None and slow._analytic is None
    data = rollout(fast)
    rollout(slow)  # the same draws on the reference's generator
    for round_ in range(3):
        fast_metrics, slow_metrics = fast.update(data, clip=0.2), slow.update(data, clip=0.2)
        for name, value in slow_metrics.items():
            assert fast_metrics[name] == pytest.approx(value, rel=1e-4, abs=1e-6), (round_, name)
        for (name, p), q in zip(fast.policy.named_parameters(), slow.policy.parameters(), strict=True):
            torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6, msg=f"round {round_}: {name}")
        if round_ == 0:
            fast.optimizer.zero_grad(set_to_none=True)
        if round_ == 1:
            state = fast.state_dict()
            fast = make_agent(seed=5)
            fast.load_state_dict(state)


def test_gsde_uses_autograd():
    config = dataclasses.replace(CONFIG, use_sde=True)
    assert make_agent(config)._analytic is None
    with pytest.raises(ValueError, match="gSDE"):
        AnalyticPPOGradient(make_agent(config).policy)
