import copy
import math

import numpy as np
import pytest
import torch

from reedrl.agents import PPOAgent, PPOConfig, PPORollout, clipped_surrogate, gae
from reedrl.agents.ppo import (
    GaussianActorCritic,
    StackedGaussianActorCritic,
    explained_variance,
    ppo_loss,
    stacked_state_from_reference,
)
from reedrl.errors import ConfigError
from reedrl.nn import optim

OBS, ACT = 3, 2
SMALL = PPOConfig(hidden_units=16, hidden_layers=2, batch_size=8, n_epochs=2, learning_rate=1e-3)
SMALL_SDE = PPOConfig(hidden_units=16, hidden_layers=2, batch_size=8, n_epochs=2, learning_rate=1e-3, use_sde=True)



def make_agent(seed: int = 0, config: PPOConfig = SMALL) -> PPOAgent:
    return PPOAgent(OBS, ACT, config, generator=torch.Generator().manual_seed(seed))


def make_rollout(agent: PPOAgent, seed: int = 100, steps: int = 5, envs: int = 4) -> PPORollout:
    """A rollout acted by ``agent`` on random observations, with random advantages/returns.
    The agent acts (advancing its generator): build it once per agent before comparing."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(steps, envs, OBS)).astype(np.float32)
    acted = [agent.act(obs[t]) for t in range(steps)]
    return PPORollout(
        obs=obs,
        raw_actions=np.stack([a.raw_actions for a in acted]),
        log_probs=np.stack([a.log_probs for a in acted]),
        advantages=rng.normal(size=(steps, envs)).astype(np.float32),
        returns=rng.normal(size=(steps, envs)).astype(np.float32),
        values=np.stack([a.values for a in acted]),
    )


def params(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


# ------------------------------------------------------------------- GAE
# Hand case, gamma = lam = 0.5 (so gamma * lam = 0.25); columns are the two envs.
# env 0 terminates at t=1 (next_values[1] = 100 must be ignored):
#   deltas = [1 + .5*2 - 1, 0 - 2, 2 + .5*0 - 1, 1 + .5*4 - 0] = [1, -2, 1, 3]
#   A3 = 3; A2 = 1 + .25*3 = 1.75; A1 = -2 (trace cut); A0 = 1 + .25*(-2) = 0.5
# env 1 is truncated at t=2 (bootstraps from the final obs' value 2, not from v[3] = 1):
#   deltas = [0 + .5*0 - 2, 1 + .5*2 - 0, 1 + .5*2 - 2, 2 + .5*2 - 1] = [-2, 2, 0, 2]
#   A3 = 2; A2 = 0 (trace cut); A1 = 2 + .25*0 = 2; A0 = -2 + .25*2 = -1.5
# returns = A + values.
REWARDS = np.array([[1, 0], [0, 1], [2, 1], [1, 2]], dtype=np.float64)
VALUES = np.array([[1, 2], [2, 0], [1, 2], [0, 1]], dtype=np.float64)
NEXT_VALUES = np.array([[2, 0], [100, 2], [0, 2], [4, 2]], dtype=np.float64)
TERMINATED = np.array([[False, False], [True, False], [False, False], [False, False]])
TRUNCATED = np.array([[False, False], [False, False], [False, True], [False, False]])
ADVANTAGES = np.array([[0.5, -1.5], [-2.0, 2.0], [1.75, 0.0], [3.0, 2.0]])
RETURNS = np.array([[1.5, 0.5], [0.0, 2.0], [2.75, 2.0], [3.0, 3.0]])


def test_gae_hand_case_with_truncation_and_termination():
    advantages, returns = gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, gamma=0.5, lam=0.5)
    np.testing.assert_allclose(advantages, ADVANTAGES, rtol=0, atol=1e-12)
    np.testing.assert_allclose(returns, RETURNS, rtol=0, atol=1e-12)
    assert isinstance(advantages, np.ndarray) and advantages.dtype == np.float64


def test_truncation_as_terminal_stops_the_bootstrap():
    # env 1 at t=2 now terminal: delta = 1 - 2 = -1 = A2; A1 = 2 + .25*(-1) = 1.75;
    # A0 = -2 + .25*1.75 = -1.5625. env 0 is unchanged.
    agent = PPOAgent(OBS, ACT, PPOConfig(hidden_units=8, gamma=0.5, gae_lambda=0.5, truncation_as_terminal=True),
                     generator=torch.Generator().manual_seed(0))
    advantages, returns = agent.compute_gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED)
    np.testing.assert_allclose(advantages[:, 1], [-1.5625, 1.75, -1.0, 2.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(returns[:, 1], [0.4375, 1.75, 1.0, 3.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(advantages[:, 0], ADVANTAGES[:, 0], rtol=0, atol=1e-12)
    # Off (the default), compute_gae is plain gae with the config's gamma and lambda.
    agent = PPOAgent(OBS, ACT, PPOConfig(hidden_units=8, gamma=0.5, gae_lambda=0.5), generator=torch.Generator())
    np.testing.assert_allclose(agent.compute_gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED)[0], ADVANTAGES)


def test_gae_torch_in_torch_out_equal_to_numpy():
    rng = np.random.default_rng(0)
    shape = (7, 3)
    r, v, nv = (rng.normal(size=shape).astype(np.float32) for _ in range(3))
    term, trunc = rng.random(shape) < 0.2, rng.random(shape) < 0.2
    adv_np, ret_np = gae(r, v, nv, term, trunc, 0.99, 0.92)
    adv_t, ret_t = gae(*(torch.from_numpy(x) for x in (r, v, nv, term, trunc)), 0.99, 0.92)
    assert isinstance(adv_t, torch.Tensor) and isinstance(ret_t, torch.Tensor)
    assert adv_t.dtype == torch.float32 and adv_np.dtype == np.float32
    np.testing.assert_allclose(adv_t.numpy(), adv_np, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(ret_t.numpy(), ret_np, rtol=1e-6, atol=1e-6)
    # The hand case through torch too.
    adv_hand, _ = gae(*(torch.from_numpy(x) for x in (REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED)), 0.5, 0.5)
    np.testing.assert_allclose(adv_hand.numpy(), ADVANTAGES)


def test_gae_errors_are_clear():
    args = [REWARDS, VALUES, NEXT_VALUES, TERMINATED, TRUNCATED]
    with pytest.raises(ValueError, match=r"next_values has shape \(3, 2\), expected \(T, n_envs\) = \(4, 2\)"):
        gae(REWARDS, VALUES, NEXT_VALUES[:3], TERMINATED, TRUNCATED, 0.99, 0.9)
    with pytest.raises(ValueError, match=r"rewards must have shape \(T, n_envs\), got \(4,\)"):
        gae(*(x[:, 0] for x in args), 0.99, 0.9)
    with pytest.raises(TypeError, match="terminated must be a bool mask"):
        gae(REWARDS, VALUES, NEXT_VALUES, TERMINATED.astype(np.float32), TRUNCATED, 0.99, 0.9)
    with pytest.raises(TypeError, match="all numpy arrays or all torch tensors"):
        gae(torch.from_numpy(REWARDS), VALUES, NEXT_VALUES, TERMINATED, TRUNCATED, 0.99, 0.9)
    with pytest.raises(ValueError, match="gamma and lam"):
        gae(*args, 0.99, 1.5)


# ---------------------------------------------------------------- losses
def test_clipped_surrogate_hand_case():
    # ratios 1.5 / 0.5 (outside [0.8, 1.2]) with both signs of advantage, and 1.1 inside:
    #   A=+1, r=1.5 -> min(1.5, 1.2) = 1.2   (clipped: no gradient)
    #   A=-1, r=1.5 -> min(-1.5, -1.2) = -1.5 (unclipped: pessimistic side)
    #   A=+1, r=0.5 -> min(0.5, 0.8) = 0.5   (unclipped)
    #   A=-1, r=0.5 -> min(-0.5, -0.8) = -0.8 (clipped: no gradient)
    #   A=+2, r=1.1 -> 2.2
    # loss = -(1.2 - 1.5 + 0.5 - 0.8 + 2.2) / 5 = -0.32
    ratio = torch.tensor([1.5, 1.5, 0.5, 0.5, 1.1], dtype=torch.float64)
    advantages = torch.tensor([1.0, -1.0, 1.0, -1.0, 2.0], dtype=torch.float64)
    log_prob = ratio.log().requires_grad_(True)
    loss = clipped_surrogate(log_prob, torch.zeros(5, dtype=torch.float64), advantages, clip=0.2)
    assert loss.item() == pytest.approx(-0.32, abs=1e-12)
    loss.backward()
    # d(-r A / 5) / d log r = -r A / 5 where unclipped, 0 where the clip is active.
    expected = torch.tensor([0.0, 0.3, -0.1, 0.0, -0.44], dtype=torch.float64)
    torch.testing.assert_close(log_prob.grad, expected, rtol=0, atol=1e-12)


def test_ppo_loss_composition():
    agent = make_agent()
    g = torch.Generator().manual_seed(3)
    obs, actions = torch.randn(6, OBS, generator=g), torch.randn(6, ACT, generator=g)
    old_log_probs, advantages, returns = (torch.randn(6, generator=g) for _ in range(3))
    loss, metrics = ppo_loss(agent.policy, obs, actions, old_log_probs, advantages, returns, 0.2,
                             vf_coef=0.5, ent_coef=0.1, normalize_advantage=True)
    mean, std, _ = agent.policy.distribution(obs)
    normal = torch.distributions.Normal(mean, std)
    log_prob, entropy = normal.log_prob(actions).sum(-1), normal.entropy().sum(-1)
    norm_adv = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    value_loss = (agent.policy.value(obs) - returns).square().mean()
    expected = clipped_surrogate(log_prob, old_log_probs, norm_adv, 0.2) + 0.5 * value_loss - 0.1 * entropy.mean()
    torch.testing.assert_close(loss, expected)
    torch.testing.assert_close(metrics["train/entropy"], entropy.mean().detach())
    ratio = (log_prob - old_log_probs).exp()
    torch.testing.assert_close(metrics["train/clip_fraction"], ((ratio - 1).abs() > 0.2).float().mean())


# ---------------------------------------------------------------- acting
def test_act_shapes_clipping_and_log_prob():
    agent = make_agent(config=PPOConfig(hidden_units=16, hidden_layers=2, log_std_init=1.0))
    obs = np.random.default_rng(0).normal(size=(64, OBS)).astype(np.float32)
    step = agent.act(obs)
    assert step.actions.shape == step.raw_actions.shape == (64, ACT)
    assert step.log_probs.shape == step.values.shape == (64,)
    assert np.all(np.abs(step.actions) <= 1.0) and np.any(np.abs(step.raw_actions) > 1.0)  # std e = 2.7
    np.testing.assert_array_equal(step.actions, np.clip(step.raw_actions, -1, 1))
    obs_t = torch.from_numpy(obs)
    mean, std, _ = agent.policy.distribution(obs_t)
    expected = torch.distributions.Normal(mean, std).log_prob(torch.from_numpy(step.raw_actions)).sum(-1)
    np.testing.assert_allclose(step.log_probs, expected.detach().numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(step.values, agent.value(obs))
    det = agent.act(obs, deterministic=True)
    np.testing.assert_array_equal(det.raw_actions, agent.act(obs, deterministic=True).raw_actions)
    np.testing.assert_allclose(det.raw_actions, mean.detach().numpy())
    with pytest.raises(ValueError, match="obs_dim=3"):
        agent.act(np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r"\(n_envs, obs_dim\)"):
        agent.value(np.zeros(OBS))


def test_initialisation_follows_sb3():
    agent = make_agent(config=PPOConfig(hidden_units=16, hidden_layers=2, log_std_init=-0.5))
    p = agent.policy
    w = p.value_net.weight.detach()
    torch.testing.assert_close(w @ w.T, torch.eye(1))  # orthogonal rows, gain 1
    w = p.action_net.weight.detach()
    torch.testing.assert_close(w @ w.T, 0.01**2 * torch.eye(ACT))
    for member in (0, 1):  # the policy's and the value's square hidden layer: sqrt(2) * orthogonal
        w = p.trunks[2].weight[member].detach()
        torch.testing.assert_close(w.T @ w, 2.0 * torch.eye(16), atol=1e-5, rtol=0)
    assert all(torch.all(b == 0) for name, b in p.named_parameters() if name.endswith("bias"))
    assert torch.all(p.log_std == -0.5) and p.log_std.shape == (ACT,)


# ----------------------------------------------------------------- gSDE
def test_gsde_log_prob_matches_the_sampled_action_and_its_law():
    agent = make_agent(config=SMALL_SDE)
    assert agent.policy.log_std.shape == (16, ACT)
    obs = np.random.default_rng(1).normal(size=(1, OBS)).astype(np.float32)
    many = np.repeat(obs, 4000, axis=0)  # one noise matrix per row: 4000 independent draws
    step = agent.act(many)
    mean, std, latent = agent.policy.distribution(torch.from_numpy(many))
    # The log-prob act returns is the one update recomputes for the same raw action.
    log_prob, _, _ = agent.policy.evaluate(torch.from_numpy(many), torch.from_numpy(step.raw_actions))
    np.testing.assert_allclose(step.log_probs, log_prob.detach().numpy(), rtol=1e-5, atol=1e-5)
    # std^2 = z^2 @ exp(log_std)^2 (+1e-6) written out, and the samples follow it.
    z = latent[0].detach().double()
    expected_std = torch.sqrt(z.square() @ agent.policy.log_std.detach().double().exp().square() + 1e-6)
    torch.testing.assert_close(std[0].detach().double(), expected_std, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(step.raw_actions.mean(0), mean[0].detach().numpy(), atol=4 * expected_std.max().item() / math.sqrt(4000))
    np.testing.assert_allclose(step.raw_actions.std(0), expected_std.numpy(), rtol=0.06)


def test_gsde_noise_resampled_on_schedule():
    agent = make_agent(config=SMALL_SDE)  # sde_sample_freq = 4
    obs = np.random.default_rng(2).normal(size=(3, OBS)).astype(np.float32)
    raw = [agent.act(obs).raw_actions for _ in range(9)]
    for t in (1, 2, 3, 5, 6, 7):  # same obs + same noise matrix = same action
        np.testing.assert_array_equal(raw[t], raw[t - 1])
    assert not np.array_equal(raw[4], raw[3]) and not np.array_equal(raw[8], raw[7])
    assert not np.array_equal(raw[0][0], raw[0][1])  # each env has its own matrix
    agent.act(obs, deterministic=True)  # does not advance the schedule
    np.testing.assert_array_equal(agent.act(obs).raw_actions, raw[8])
    agent.reset_noise()
    assert not np.array_equal(agent.act(obs).raw_actions, raw[8])
    # -1: one draw until the next update / reset_noise.
    agent = make_agent(config=PPOConfig(hidden_units=16, hidden_layers=2, batch_size=8, n_epochs=1, use_sde=True,
                                        sde_sample_freq=-1))
    first = agent.act(obs).raw_actions
    for _ in range(6):
        np.testing.assert_array_equal(agent.act(obs).raw_actions, first)
    agent.update(make_rollout(agent))
    after = [agent.act(obs).raw_actions for _ in range(2)]
    np.testing.assert_array_equal(after[0], after[1])
    assert not np.allclose(after[0], first)


# -------------------------------------------------------------- updating
def test_update_metrics_and_changes():
    agent = make_agent()
    rollout = make_rollout(agent)
    before = params(agent.policy)
    metrics = agent.update(rollout, epochs=3, clip=0.1)
    expected = {"train/loss", "train/policy_loss", "train/value_loss", "train/entropy", "train/approx_kl",
                "train/clip_fraction", "train/explained_variance", "train/clip_range", "train/std", "train/epochs"}
    assert set(metrics) == expected and all(isinstance(v, float) for v in metrics.values())
    assert metrics["train/clip_range"] == 0.1 and metrics["train/epochs"] == 3.0
    assert metrics["train/approx_kl"] >= 0 and 0 <= metrics["train/clip_fraction"] <= 1
    # 20 samples, minibatch 8: 3 Adam steps per epoch (8, 8, 4).
    assert agent.optimizer.state_dict()["state"][0]["step"].item() == 9
    after = params(agent.policy)
    assert all(not torch.equal(before[k], after[k]) for k in before)
    values, returns = rollout.values.reshape(-1), rollout.returns.reshape(-1)
    assert metrics["train/explained_variance"] == pytest.approx(1 - np.var(returns - values) / np.var(returns), rel=1e-5)
    assert math.isnan(explained_variance(torch.zeros(3), torch.ones(3)).item())  # constant targets


def test_update_rejects_bad_rollouts():
    agent = make_agent()
    rollout = make_rollout(agent)
    bad = PPORollout(rollout.obs, rollout.raw_actions, rollout.log_probs[:, :3], rollout.advantages,
                     rollout.returns, rollout.values)
    with pytest.raises(ValueError, match=r"PPORollout.log_probs has shape \(5, 3\), expected \(5, 4\)"):
        agent.update(bad)
    with pytest.raises(ValueError, match="obs_dim=3"):
        agent.update(PPORollout(rollout.obs[..., :2], *[getattr(rollout, k) for k in
                                ("raw_actions", "log_probs", "advantages", "returns", "values")]))
    with pytest.raises(ValueError, match="epochs"):
        agent.update(rollout, epochs=0)


def test_clip_schedule():
    assert PPOConfig().clip_at(0.25) == 0.2
    bpref = PPOConfig(clip_range=0.4, clip_decay=True)
    assert bpref.clip_at(1.0) == 0.4 and bpref.clip_at(0.25) == pytest.approx(0.1) and bpref.clip_at(0.0) == 0.0
    with pytest.raises(ValueError, match="progress_remaining"):
        bpref.clip_at(1.5)


def test_reset_value_head_changes_only_the_value_head():
    agent = make_agent()
    agent.update(make_rollout(agent))  # non-trivial Adam state
    before = params(agent.policy)
    optimizer_before = copy.deepcopy(agent.optimizer.state_dict())
    generator_before = agent.generator.get_state()
    agent.reset_value_head()
    after = params(agent.policy)
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    assert changed == {"value_net.weight", "value_net.bias"}
    assert torch.all(after["value_net.bias"] == 0) and not torch.all(before["value_net.bias"] == 0)
    w = agent.policy.value_net.weight.detach()
    torch.testing.assert_close(w @ w.T, torch.eye(1))
    state = agent.optimizer.state_dict()
    assert state["param_groups"] == optimizer_before["param_groups"]
    for index, moments in optimizer_before["state"].items():
        for name, value in moments.items():
            assert torch.equal(state["state"][index][name], value)
    # Written in place: the optimiser still steps the very tensors the policy holds.
    assert any(p is agent.policy.value_net.weight for p in agent.optimizer.param_groups[0]["params"])
    assert not torch.equal(agent.generator.get_state(), generator_before)  # drawn from the generator


@pytest.mark.parametrize("config", [SMALL, SMALL_SDE], ids=["gaussian", "gsde"])
def test_same_seed_gives_identical_updates_and_different_seed_does_not(config):
    agents = [make_agent(0, config), make_agent(0, config), make_agent(1, config)]
    rollouts = [make_rollout(a) for a in agents]
    metrics = [a.update(r) for a, r in zip(agents, rollouts, strict=True)]
    assert metrics[0] == metrics[1] and metrics[0] != metrics[2]
    p = [params(a.policy) for a in agents]
    assert all(torch.equal(p[0][k], p[1][k]) for k in p[0])
    assert not all(torch.equal(p[0][k], p[2][k]) for k in p[0])
    obs = np.ones((4, OBS), dtype=np.float32)
    np.testing.assert_array_equal(agents[0].act(obs).raw_actions, agents[1].act(obs).raw_actions)


@pytest.mark.parametrize("config", [SMALL, SMALL_SDE], ids=["gaussian", "gsde"])
def test_state_dict_round_trip_continues_bit_identically(config):
    agent = make_agent(0, config)
    agent.update(make_rollout(agent, seed=1))
    obs = np.random.default_rng(5).normal(size=(4, OBS)).astype(np.float32)
    agent.act(obs)
    agent.act(obs)  # mid-way through a gSDE noise period
    saved = copy.deepcopy(agent.state_dict())
    restored = make_agent(7, config)
    restored.load_state_dict(saved)

    def continue_(a: PPOAgent) -> tuple:
        acted = [a.act(obs).raw_actions for _ in range(3)]
        metrics = a.update(make_rollout(a, seed=2))
        return acted, metrics, params(a.policy), a.act(obs).raw_actions

    original, copied = continue_(agent), continue_(restored)
    for x, y in zip(original[0], copied[0], strict=True):
        np.testing.assert_array_equal(x, y)
    assert original[1] == copied[1]
    assert all(torch.equal(original[2][k], copied[2][k]) for k in original[2])
    np.testing.assert_array_equal(original[3], copied[3])


def test_agent_needs_a_generator():
    with pytest.raises(TypeError, match="torch.Generator"):
        PPOAgent(OBS, ACT, SMALL, generator=None)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="act_dim"):
        PPOAgent(OBS, 0, SMALL, generator=torch.Generator())


# ---------------------------------------------------------------- config
@pytest.mark.parametrize(
    "field, value",
    [
        ("learning_rate", 0.0), ("learning_rate", float("nan")), ("learning_rate", "3e-4"),
        ("n_steps", 0), ("batch_size", -1), ("n_epochs", 1.5), ("unsuper_n_epochs", 0),
        ("hidden_units", True), ("hidden_layers", 0),
        ("gamma", 1.5), ("gae_lambda", -0.1),
        ("clip_range", 0.0), ("clip_range", 1.0),
        ("ent_coef", -0.1), ("vf_coef", float("inf")), ("max_grad_norm", -1.0), ("adam_eps", 0),
        ("log_std_init", float("inf")),
        ("clip_decay", 1), ("use_sde", "yes"), ("truncation_as_terminal", None), ("normalize_advantage", 0),
        ("sde_sample_freq", 0), ("sde_sample_freq", -2), ("gradient", "manual"),
    ],
)
def test_bad_config_values_name_the_field(field, value):
    with pytest.raises(ConfigError, match=rf"ppo\.{field}\b"):
        PPOConfig(**{field: value})


def test_defaults_are_the_papers():
    c = PPOConfig()
    assert (c.learning_rate, c.n_steps, c.batch_size, c.gamma, c.clip_range, c.ent_coef, c.gae_lambda) == (
        5e-5, 500, 128, 0.99, 0.2, 0.0, 0.92)
    assert (c.hidden_units, c.hidden_layers, c.n_epochs, c.unsuper_n_epochs) == (256, 3, 20, 50)
    assert not (c.use_sde or c.clip_decay or c.truncation_as_terminal) and c.normalize_advantage


# -------------------------------------------------------------- learning
class PointMass:
    """``n`` 2-D points: x' = clip(x + 0.25 a, -2, 2), reward -|x'|, terminated within 0.1 of the
    origin, truncated after ``horizon`` steps; start uniform in [-1, 1]^2; auto-reset."""

    def __init__(self, n: int, horizon: int, seed: int) -> None:
        self.horizon, self.rng = horizon, np.random.default_rng(seed)
        self.x = self.rng.uniform(-1, 1, (n, 2))
        self.t = np.zeros(n, dtype=int)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, ...]:
        x = np.clip(self.x + 0.25 * action, -2, 2)
        distance = np.linalg.norm(x, axis=1)
        self.t += 1
        terminated = distance < 0.1
        truncated = (self.t >= self.horizon) & ~terminated
        final = x.copy()
        done = terminated | truncated
        x[done] = self.rng.uniform(-1, 1, (int(done.sum()), 2))
        self.t[done] = 0
        self.x = x
        return x.copy(), -distance, terminated, truncated, final


def greedy_return(agent: PPOAgent, starts: np.ndarray, horizon: int) -> float:
    x, total, alive = starts.copy(), np.zeros(len(starts)), np.ones(len(starts), dtype=bool)
    for _ in range(horizon):
        x = np.clip(x + 0.25 * agent.act(x.astype(np.float32), deterministic=True).actions, -2, 2)
        distance = np.linalg.norm(x, axis=1)
        total -= np.where(alive, distance, 0.0)
        alive &= distance >= 0.1
    return float(total.mean())


@pytest.mark.parametrize("use_sde", [False, True], ids=["gaussian", "gsde"])
def test_ppo_learns_to_reach_the_origin(use_sde):
    config = PPOConfig(learning_rate=1e-3, n_steps=32, batch_size=128, n_epochs=10, hidden_units=32,
                       hidden_layers=2, use_sde=use_sde, log_std_init=-1.0 if use_sde else -0.5)
    agent = PPOAgent(2, 2, config, generator=torch.Generator().manual_seed(0))
    env, horizon = PointMass(16, 20, seed=1), 20
    starts = np.random.default_rng(2).uniform(-1, 1, (64, 2))
    before = greedy_return(agent, starts, horizon)  # the initial mean action is ~0: about -15
    obs = env.x.copy()
    for _ in range(10):
        columns: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "step", "r", "next_v", "term", "trunc")}
        for _ in range(config.n_steps):
            step = agent.act(obs.astype(np.float32))
            next_obs, reward, terminated, truncated, final = env.step(step.actions)
            for key, value in zip(columns, (obs, step, reward, agent.value(final.astype(np.float32)),
                                            terminated, truncated), strict=True):
                columns[key].append(value)
            obs = next_obs
        values = np.stack([s.values for s in columns["step"]])
        advantages, returns = agent.compute_gae(np.stack(columns["r"]).astype(np.float32), values,
                                                np.stack(columns["next_v"]), np.stack(columns["term"]),
                                                np.stack(columns["trunc"]))
        agent.update(PPORollout(np.stack(columns["obs"]), np.stack([s.raw_actions for s in columns["step"]]),
                                np.stack([s.log_probs for s in columns["step"]]), advantages, returns, values))
    after = greedy_return(agent, starts, horizon)
    assert before < -12, before
    assert after > -2.5, (before, after)  # optimal is about -0.8


# ------------------------------------------------- the stacked fast path against the reference
@pytest.mark.parametrize("use_sde", [False, True])
def test_stacked_actor_critic_equals_the_reference_networks_from_the_same_draws(use_sde):
    """The agent's stacked trunks (one baddbmm per layer for policy and value) and the plain
    GaussianActorCritic: the same parameters from the same generator, the same outputs, the
    same gradients, and the same parameters after Adam steps on PPO's loss."""
    nets = []
    for cls in (GaussianActorCritic, StackedGaussianActorCritic):
        net = cls(OBS, ACT, 16, 3, use_sde)
        net.reset_parameters(torch.Generator().manual_seed(3), -0.5)
        nets.append(net)
    reference, stacked = nets
    converted = stacked_state_from_reference(reference.state_dict())
    assert converted.keys() == stacked.state_dict().keys()
    for key, value in stacked.state_dict().items():
        assert torch.equal(value, converted[key]), key  # bit-identical initialisation
    rng = torch.Generator().manual_seed(4)
    obs, actions = torch.randn(64, OBS, generator=rng), torch.randn(64, ACT, generator=rng)
    old, advantages, returns = torch.randn(64, generator=rng) - 3, torch.randn(64, generator=rng), torch.randn(64, generator=rng)
    for a, b in zip(reference.evaluate(obs, actions), stacked.evaluate(obs, actions), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(reference.value(obs), stacked.value(obs), rtol=1e-5, atol=1e-6)
    for a, b in zip(reference.distribution(obs), stacked.distribution(obs), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    optimisers = [optim.adam(net.parameters(), lr=1e-3, eps=1e-5) for net in nets]
    for _ in range(5):
        for net, optimiser in zip(nets, optimisers, strict=True):
            loss, _ = ppo_loss(net, obs, actions, old, advantages, returns, 0.2, vf_coef=0.5, ent_coef=0.01,
                               normalize_advantage=True)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
    after = stacked_state_from_reference(reference.state_dict())
    for key, value in stacked.state_dict().items():
        torch.testing.assert_close(value, after[key], rtol=1e-4, atol=1e-6, msg=key)
    moved = stacked_state_from_reference(nets[0].state_dict())["trunks.0.weight"]
    assert not torch.equal(moved, converted["trunks.0.weight"])  # the steps did change the weights


def test_an_agent_loads_a_checkpoint_of_the_reference_layout():
    agent = make_agent()
    state = agent.state_dict()
    reference = GaussianActorCritic(OBS, ACT, agent.config.hidden_units, agent.config.hidden_layers, False)
    reference.reset_parameters(torch.Generator().manual_seed(9), 0.0)
    state = {**state, "policy": reference.state_dict()}
    other = make_agent()
    other.load_state_dict(state)
    obs = torch.randn(8, OBS)
    torch.testing.assert_close(other.policy.value(obs), reference.value(obs), rtol=1e-5, atol=1e-6)
