"""MRN's pure parts: the bilevel outer loss (against hand computations) and its schedule."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import torch
import torch.nn.functional as F

from reedrl.agents.sac import SACAgent, SACConfig
from reedrl.algorithms.mrn import MRNConfig, bilevel_due, outer_loss
from reedrl.errors import ConfigError
from reedrl.nn import EnsembleMLP

LR, GAMMA, WEIGHT = 0.1, 0.9, 0.1


def _linear_critic(weight: torch.Tensor, bias: torch.Tensor) -> EnsembleMLP:
    """Twin linear critic Q_k(x) = x . w_k + b_k; weight (2, D), bias (2,)."""
    critic = EnsembleMLP(2, weight.shape[1], 1, hidden_units=1, hidden_layers=0)
    with torch.no_grad():
        critic.layers[0].weight.copy_(weight.unsqueeze(-1))
        critic.layers[0].bias.copy_(bias.reshape(2, 1, 1))
    return critic


def _hand_outer_loss(weight, bias, x, rewards, not_done, target_v, first_1, first_2, labels) -> torch.Tensor:
    """The same loss written out for a linear critic: closed-form MSE gradient, SGD step,
    Bradley-Terry log-likelihood through logsigmoid (no autograd.grad, no log_softmax)."""
    batch = x.shape[0]
    y = rewards[:, 0] + not_done[:, 0] * GAMMA * target_v[:, 0]  # (B,)
    total = torch.zeros(())
    for k in range(2):
        error = x @ weight[k] + bias[k] - y  # (B,)
        # d/dw mean_b (x_b.w + b - y_b)^2 = 2/B sum_b e_b x_b ; d/db = 2/B sum_b e_b
        w_new = weight[k] - LR * (2.0 / batch) * (x.T @ error)
        b_new = bias[k] - LR * (2.0 / batch) * error.sum()
        diff = (first_1 @ w_new + b_new) - (first_2 @ w_new + b_new)  # logit_1 - logit_2
        log_p1, log_p2 = F.logsigmoid(diff), F.logsigmoid(-diff)
        total = total + (-(labels * log_p1 + (1 - labels) * log_p2)).mean()
    return WEIGHT * total


def _problem(seed: int = 0, batch: int = 6, pairs: int = 4, obs_dim: int = 3, act_dim: int = 2):
    g = torch.Generator().manual_seed(seed)
    d = obs_dim + act_dim
    return {
        "weight": torch.randn(2, d, generator=g) * 0.5,
        "bias": torch.randn(2, generator=g) * 0.5,
        "obs": torch.randn(batch, obs_dim, generator=g),
        "act": torch.rand(batch, act_dim, generator=g) * 2 - 1,
        "rewards": torch.randn(batch, 1, generator=g),
        "not_done": torch.tensor([[1.0], [0.0], [1.0], [1.0], [0.0], [1.0]])[:batch],
        "target_v": torch.randn(batch, 1, generator=g),
        "first_obs_1": torch.randn(pairs, obs_dim, generator=g),
        "first_act_1": torch.rand(pairs, act_dim, generator=g) * 2 - 1,
        "first_obs_2": torch.randn(pairs, obs_dim, generator=g),
        "first_act_2": torch.rand(pairs, act_dim, generator=g) * 2 - 1,
        "labels": torch.tensor([1.0, 0.0, 0.5, 1.0])[:pairs],
    }


def _call(critic, p, **override) -> torch.Tensor:
    args = {**p, **override}
    return outer_loss(
        critic, LR, args["obs"], args["act"], args["rewards"], args["not_done"], args["target_v"],
        args["first_obs_1"], args["first_act_1"], args["first_obs_2"], args["first_act_2"],
        args["labels"], WEIGHT, GAMMA,
    )


def _hand(p, rewards: torch.Tensor | None = None, labels: torch.Tensor | None = None) -> torch.Tensor:
    return _hand_outer_loss(
        p["weight"], p["bias"], torch.cat([p["obs"], p["act"]], -1),
        p["rewards"] if rewards is None else rewards, p["not_done"], p["target_v"],
        torch.cat([p["first_obs_1"], p["first_act_1"]], -1), torch.cat([p["first_obs_2"], p["first_act_2"]], -1),
        p["labels"] if labels is None else labels,
    )


# ---------------------------------------------------------------------- outer_loss
def test_value_and_reward_gradient_match_a_hand_computation() -> None:
    p = _problem()
    critic = _linear_critic(p["weight"], p["bias"])
    rewards = p["rewards"].clone().requires_grad_(True)
    loss = _call(critic, p, rewards=rewards)
    (grad,) = torch.autograd.grad(loss, rewards)
    hand_rewards = p["rewards"].clone().requires_grad_(True)
    expected = _hand(p, rewards=hand_rewards)
    (expected_grad,) = torch.autograd.grad(expected, hand_rewards)
    assert loss.shape == ()
    torch.testing.assert_close(loss, expected)
    torch.testing.assert_close(grad, expected_grad)
    # not_done masks the bootstrap: the rows with not_done = 0 differ only through r.
    assert grad.abs().min() > 0


def test_raising_the_reward_where_the_preferred_segment_starts_lowers_the_loss() -> None:
    # 1-d obs and action; x_A = (1, 0) starts the first segment, x_B = (-1, 0) the second.
    # With the bias input, x_A.x_B + 1 = 0: a reward change at x_A moves Q'(x_A) only.
    x_a, x_b = torch.tensor([[1.0, 0.0]]), torch.tensor([[-1.0, 0.0]])
    critic = _linear_critic(torch.tensor([[0.1, -0.2], [-0.3, 0.05]]), torch.tensor([0.0, 0.1]))
    obs, act = torch.cat([x_a, x_b])[:, :1], torch.cat([x_a, x_b])[:, 1:]
    for label, sign in ((1.0, -1.0), (0.0, 1.0)):
        rewards = torch.zeros(2, 1, requires_grad=True)
        loss = outer_loss(
            critic, LR, obs, act, rewards, torch.ones(2, 1), torch.zeros(2, 1),
            x_a[:, :1], x_a[:, 1:], x_b[:, :1], x_b[:, 1:], torch.tensor([label]), WEIGHT, GAMMA,
        )
        loss.backward()
        # label 1: more reward at x_A (transition 0) helps, more at x_B (transition 1) hurts.
        assert sign * rewards.grad[0, 0] > 0 and -sign * rewards.grad[1, 0] > 0, (label, rewards.grad)


def test_equal_label_is_a_half_half_soft_target() -> None:
    p = _problem()
    critic = _linear_critic(p["weight"], p["bias"])
    half, ones, zeros = torch.full((4,), 0.5), torch.ones(4), torch.zeros(4)
    loss_half = _call(critic, p, labels=half)
    # Cross-entropy is linear in the target: CE(0.5) = (CE(1) + CE(0)) / 2, and symmetric.
    torch.testing.assert_close(loss_half, (_call(critic, p, labels=ones) + _call(critic, p, labels=zeros)) / 2)
    swapped = _call(
        critic, p, labels=half, first_obs_1=p["first_obs_2"], first_act_1=p["first_act_2"],
        first_obs_2=p["first_obs_1"], first_act_2=p["first_act_1"],
    )
    torch.testing.assert_close(loss_half, swapped)
    torch.testing.assert_close(loss_half, _hand(p, labels=half))


def test_sac_critic_is_left_unchanged_and_matches_an_sgd_step_on_a_copy() -> None:
    obs_dim, act_dim, batch, pairs = 3, 2, 8, 5
    agent = SACAgent(obs_dim, act_dim, SACConfig(hidden_units=16, hidden_layers=2), generator=torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(1)
    obs, act = torch.randn(batch, obs_dim, generator=g), torch.rand(batch, act_dim, generator=g) * 2 - 1
    rewards = torch.randn(batch, 1, generator=g).requires_grad_(True)
    not_done = (torch.rand(batch, 1, generator=g) > 0.3).float()
    target_v = torch.randn(batch, 1, generator=g)
    firsts = [torch.randn(pairs, d, generator=g) for d in (obs_dim, act_dim, obs_dim, act_dim)]
    labels = torch.tensor([1.0, 0.0, 0.5, 0.0, 1.0])
    before = copy.deepcopy(agent.critic.state_dict())

    loss = outer_loss(agent.critic, 0.05, obs, act, rewards, not_done, target_v, *firsts, labels, WEIGHT, GAMMA)
    loss.backward()
    for name, value in agent.critic.state_dict().items():
        assert torch.equal(value, before[name]), name
    assert all(q.grad is None for q in agent.critic.parameters())
    assert rewards.grad is not None and torch.isfinite(rewards.grad).all() and rewards.grad.abs().sum() > 0

    # Reference: MRN's own recipe -- a copy of the critic, F.mse_loss per head, one SGD step.
    stepped = copy.deepcopy(agent.critic)
    y = rewards.detach() + not_done * GAMMA * target_v
    q = stepped(torch.cat([obs, act], -1))
    optimiser = torch.optim.SGD(stepped.parameters(), lr=0.05)
    (F.mse_loss(q[0], y) + F.mse_loss(q[1], y)).backward()
    optimiser.step()
    with torch.no_grad():
        q1, q2 = stepped(torch.cat(firsts[:2], -1))[..., 0], stepped(torch.cat(firsts[2:], -1))[..., 0]
        target = torch.stack([labels, 1 - labels], -1)
        expected = WEIGHT * sum(F.cross_entropy(torch.stack([q1[k], q2[k]], -1), target) for k in range(2))
    torch.testing.assert_close(loss.detach(), expected)


def test_bad_inputs_are_refused() -> None:
    p = _problem()
    critic = _linear_critic(p["weight"], p["bias"])
    with pytest.raises(ValueError, match="labels"):
        _call(critic, p, labels=torch.tensor([1.0, float("nan"), 0.5, 0.0]))
    with pytest.raises(ValueError, match="rewards"):
        _call(critic, p, rewards=p["rewards"][:, 0])
    with pytest.raises(ValueError, match="first_act_2"):
        _call(critic, p, first_act_2=p["first_act_2"][:3])


# ---------------------------------------------------------------------- schedule
def test_bilevel_due_follows_mrns_absolute_step_condition() -> None:
    def due(num_meta_steps: int, steps: range, total: int = 0) -> list[int]:
        return [s for s in steps if bilevel_due(s, num_meta_steps, 10_000, total, 100)]

    # The reset step (10000) is never a meta step; the first is the next multiple.
    assert due(1000, range(0, 13_001)) == [11_000, 12_000, 13_000]
    assert due(5000, range(0, 25_001)) == [15_000, 20_000, 25_000]
    # MRN's phase is the absolute step: quadruped's 3000 does not divide 10000.
    assert due(3000, range(0, 21_001)) == [12_000, 15_000, 18_000, 21_000]
    assert bilevel_due(10_001, 1, 10_000, 0, 100) and not bilevel_due(10_000, 1, 10_000, 0, 100)
    # Feedback cut-off: due while total_feedback < max_feedback, never after.
    assert bilevel_due(20_000, 1000, 10_000, 99, 100)
    assert not bilevel_due(20_000, 1000, 10_000, 100, 100)
    assert not bilevel_due(20_000, 1000, 10_000, 150, 100)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((20_000, 0, 10_000, 0, 100), "num_meta_steps"),
        ((20_000, -5, 10_000, 0, 100), "num_meta_steps"),
        ((20_000, 1000.0, 10_000, 0, 100), "num_meta_steps"),
        ((-1, 1000, 10_000, 0, 100), "step"),
        ((20_000, 1000, -1, 0, 100), "seed_plus_unsup"),
        ((20_000, 1000, 10_000, -1, 100), "total_feedback"),
        ((20_000, 1000, 10_000, 0, True), "max_feedback"),
    ],
)
def test_bilevel_due_names_a_bad_argument(args: tuple, name: str) -> None:
    with pytest.raises(ConfigError, match=rf"\b{name} must"):
        bilevel_due(*args)


# ---------------------------------------------------------------------- config
def test_config_defaults_and_errors() -> None:
    config = MRNConfig()
    assert (config.num_meta_steps, config.outer_weight, config.outer_pairs) == (5000, 0.1, None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.outer_weight = 1.0  # type: ignore[misc]
    for field, value in (("num_meta_steps", 0), ("outer_weight", 0.0), ("outer_weight", float("nan")), ("outer_pairs", 0)):
        with pytest.raises(ConfigError, match=rf"mrn\.{field}"):
            MRNConfig(**{field: value})
