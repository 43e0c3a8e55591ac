"""PPO as PrefPPO runs it (B-Pref's Stable-Baselines3 fork), with explicit randomness.

The core only: GAE, the clipped-surrogate loss and an agent that acts and updates, with the
Gaussian actor-critic of :mod:`reedrl.agents.ppo_policy`. Collecting rollouts, observation normalisation (B-Pref's ``VecNormalize``),
rewards and schedules belong to the loop, which calls:

- ``agent.act(obs)`` each step -> clipped actions for the env, raw actions, log-probs, values;
- ``agent.compute_gae(...)`` (or :func:`gae`) at the end of a rollout, with ``next_values``
  holding the value of each step's true next state;
- ``agent.update(PPORollout(...), epochs=..., clip=config.clip_at(progress_remaining))``;
- ``agent.reset_value_head()`` once, when the unsupervised phase ends (B-Pref ``reset_value``).

Defaults follow the paper's PPO table (Paper T3); B-Pref's own values are options
(BASELINES.md section 3): ``clip_range=0.4, clip_decay=True``, ``use_sde=True``,
``truncation_as_terminal=True``. ``update`` matches SB3 ``PPO.train`` without value clipping
or ``target_kl`` (B-Pref sets neither).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import NamedTuple, TypeVar

import numpy as np
import torch
from torch.nn import functional as F

from reedrl.agents.ppo_grad import AnalyticPPOGradient, minibatch_metrics, normalized_advantages
from reedrl.agents.ppo_policy import (
    GaussianActorCritic,
    StackedGaussianActorCritic,
    gaussian_log_prob,
    stacked_state_from_reference,
)
from reedrl.errors import ConfigError
from reedrl.nn import optim

Array = TypeVar("Array", np.ndarray, torch.Tensor)
GRADIENTS = ("analytic", "autograd")


# ======================================================================== config
@dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters. Defaults: the paper's PPO table for DMC (Paper T3, T6); B-Pref's
    values (BASELINES.md section 3) are named in each field's docstring."""

    learning_rate: float = 5e-5
    """Adam learning rate, constant (Paper T3: 5e-5 DMC, 3e-4 MetaWorld; B-Pref the same)."""
    n_steps: int = 500
    """Rollout length per env; read by the loop (Paper T3: 500 DMC. The MetaWorld suite
    preset sets 250; B-Pref the same)."""
    batch_size: int = 128
    """Minibatch size of ``update`` (Paper T3: 128, 512 for cheetah; B-Pref 64 walker, 128
    quadruped and button press, 256 sweep)."""
    n_epochs: int = 20
    """Passes over the rollout per ``update`` (B-Pref ``n_epochs`` 20; the paper gives none)."""
    unsuper_n_epochs: int = 50
    """Passes per update during the unsupervised (state-entropy) phase; the loop passes it as
    ``update(..., epochs=...)`` (B-Pref ``unsuper_n_epochs`` 50)."""
    gamma: float = 0.99
    """Discount (Paper T3; B-Pref 0.99)."""
    gae_lambda: float = 0.92
    """GAE lambda (Paper T3: 0.92; B-Pref 0.92, 0.9 quadruped)."""
    clip_range: float = 0.2
    """PPO ratio clip epsilon; with ``clip_decay`` the initial value (Paper T3: 0.2; B-Pref 0.4
    with ``clip_decay``)."""
    clip_decay: bool = False
    """Decay the clip linearly from ``clip_range`` to 0 over the run, see ``clip_at`` (B-Pref
    ``linear_schedule(0.4)``; Paper T3 gives a constant 0.2)."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient (Paper T3: 0.0; B-Pref 0.0)."""
    vf_coef: float = 0.5
    """Value-loss coefficient (B-Pref / SB3 default 0.5; the paper gives none)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip (B-Pref / SB3 default 0.5)."""
    adam_eps: float = 1e-5
    """Adam epsilon (B-Pref / SB3 ``ActorCriticPolicy``: 1e-5 "to avoid NaN")."""
    hidden_units: int = 256
    """Units per hidden layer, policy and value MLPs (Paper T6: PPO 3 x 256; B-Pref scripts 256)."""
    hidden_layers: int = 3
    """Hidden tanh layers of each of the separate policy and value MLPs (Paper T6: 3; B-Pref
    scripts 3, SB3's default tanh)."""
    log_std_init: float = 0.0
    """Initial log-std: of the diagonal Gaussian, or of every entry of the gSDE std matrix
    (B-Pref / SB3 ``ActorCriticPolicy`` 0.0, also with gSDE; only SB3's distribution class and
    rl-zoo default to -2)."""
    use_sde: bool = False
    """Generalised state-dependent exploration (gSDE, full_std, features = the policy's last
    hidden layer, not learned) instead of the diagonal Gaussian (BASELINES.md: default off;
    B-Pref ``--use-sde 1``)."""
    sde_sample_freq: int = 4
    """With ``use_sde``: draw new noise matrices every this many ``act`` calls, counted from the
    first ``act`` after an ``update`` or ``reset_noise``; -1 = only then (B-Pref ``--sde-freq
    4``; SB3's -1)."""
    truncation_as_terminal: bool = False
    """``compute_gae`` treats time-limit truncations as terminal: no bootstrap from the final
    observation (B-Pref's SB3 fork; BASELINES.md: off, truncations bootstrap as SB3 2.x)."""
    normalize_advantage: bool = True
    """Normalise advantages per minibatch, (A - mean) / (std + 1e-8) (B-Pref / SB3)."""
    gradient: str = "analytic"
    """How ``update`` computes the minibatch gradient: ``analytic``, the hand-written backward
    pass of :mod:`reedrl.agents.ppo_grad` (about 1.4x faster per minibatch at the paper's sizes;
    the diagonal Gaussian only, so with ``use_sde`` the update uses autograd), or ``autograd``,
    the reference (``ppo_loss`` + ``backward``). The two are equal up to float rounding
    (``tests/agents/test_ppo_grad.py``): an implementation choice of reedrl's, not a
    hyper-parameter, so it has no paper or B-Pref source."""

    def __post_init__(self) -> None:
        for name in ("n_steps", "batch_size", "n_epochs", "unsuper_n_epochs", "hidden_units", "hidden_layers"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"ppo.{name} must be a positive integer, got {value!r}")
        for name in ("learning_rate", "max_grad_norm", "adam_eps"):
            value = _real(self, name)
            if not value > 0 or not math.isfinite(value):
                raise ConfigError(f"ppo.{name} must be positive and finite, got {value!r}")
        for name in ("ent_coef", "vf_coef"):
            value = _real(self, name)
            if not value >= 0 or not math.isfinite(value):
                raise ConfigError(f"ppo.{name} must be non-negative and finite, got {value!r}")
        for name in ("gamma", "gae_lambda"):
            if not 0 <= _real(self, name) <= 1:
                raise ConfigError(f"ppo.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if not 0 < _real(self, "clip_range") < 1:
            raise ConfigError(f"ppo.clip_range must be in (0, 1), got {self.clip_range!r}")
        if not math.isfinite(_real(self, "log_std_init")):
            raise ConfigError(f"ppo.log_std_init must be finite, got {self.log_std_init!r}")
        for name in ("clip_decay", "use_sde", "truncation_as_terminal", "normalize_advantage"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"ppo.{name} must be true or false, got {getattr(self, name)!r}")
        freq = self.sde_sample_freq
        if not isinstance(freq, int) or isinstance(freq, bool) or not (freq >= 1 or freq == -1):
            raise ConfigError(f"ppo.sde_sample_freq must be a positive integer or -1, got {freq!r}")
        if self.gradient not in GRADIENTS:
            raise ConfigError(f"ppo.gradient must be one of {', '.join(GRADIENTS)}, got {self.gradient!r}")

    def clip_at(self, progress_remaining: float) -> float:
        """The clip for an update at ``progress_remaining`` (1 at the start of the run, 0 at the
        end, as SB3's schedules): ``clip_range``, times ``progress_remaining`` with
        ``clip_decay`` (B-Pref ``linear_schedule``)."""
        if not 0 <= progress_remaining <= 1:
            raise ValueError(f"progress_remaining must be in [0, 1], got {progress_remaining}")
        return self.clip_range * progress_remaining if self.clip_decay else self.clip_range


def _real(config: PPOConfig, name: str) -> float:
    value = getattr(config, name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"ppo.{name} must be a number, got {value!r}")
    return float(value)


# =========================================================================== GAE
def gae(
    rewards: Array,
    values: Array,
    next_values: Array,
    terminated: Array,
    truncated: Array,
    gamma: float,
    lam: float,
) -> tuple[Array, Array]:
    """Generalised advantage estimation over a rollout; every input ``(T, n_envs)``.

    ``next_values[t]`` is the value of step ``t``'s true next state: for a truncated step the
    final observation before the auto-reset, for the last row the state after the rollout;
    for a terminated step it is ignored. ``terminated`` and ``truncated`` are bool masks.

    - ``delta_t = r_t + gamma * (1 - terminated_t) * next_values_t - values_t``
    - ``A_t = delta_t + gamma * lam * (1 - done_t) * A_{t+1}``, ``done = terminated | truncated``,
      ``A_T = 0``: the trace stops at every episode end, while a truncation still bootstraps
      its own delta (SB3 2.x folds the time-limit bootstrap into the reward instead: the same).
    - ``returns = advantages + values`` (the value target).

    Numpy in, numpy out; torch in, torch out (same device). Floating dtype: the promotion of
    the three value inputs, at least float32. B-Pref's fork treats the time limit as terminal:
    pass ``terminated | truncated`` as ``terminated`` (``PPOAgent.compute_gae`` does with
    ``truncation_as_terminal``).
    """
    inputs = {"rewards": rewards, "values": values, "next_values": next_values,
              "terminated": terminated, "truncated": truncated}
    if all(isinstance(x, torch.Tensor) for x in inputs.values()):
        is_torch = True
    elif all(isinstance(x, np.ndarray) for x in inputs.values()):
        is_torch = False
    else:
        kinds = ", ".join(f"{k}={type(v).__name__}" for k, v in inputs.items())
        raise TypeError(f"gae: pass all numpy arrays or all torch tensors, got {kinds}")
    shape = tuple(rewards.shape)
    if len(shape) != 2:
        raise ValueError(f"gae: rewards must have shape (T, n_envs), got {shape}")
    for name, x in inputs.items():
        if tuple(x.shape) != shape:
            raise ValueError(f"gae: {name} has shape {tuple(x.shape)}, expected (T, n_envs) = {shape} like rewards")
    for name in ("terminated", "truncated"):
        dtype = inputs[name].dtype
        if dtype not in (torch.bool, np.bool_):
            raise TypeError(f"gae: {name} must be a bool mask, got dtype {dtype}")
    if not (0 <= gamma <= 1 and 0 <= lam <= 1):
        raise ValueError(f"gae: gamma and lam must be in [0, 1], got gamma={gamma}, lam={lam}")

    if is_torch:
        dtype = torch.promote_types(torch.promote_types(rewards.dtype, values.dtype), next_values.dtype)
        dtype = torch.promote_types(dtype, torch.float32)
        r, v, nv = (x.to(dtype) for x in (rewards, values, next_values))
        not_terminal = (~terminated).to(dtype)
        not_done = (~(terminated | truncated)).to(dtype)
        advantages = torch.zeros_like(r)
    else:
        dtype = np.result_type(rewards.dtype, values.dtype, next_values.dtype, np.float32)
        r, v, nv = (x.astype(dtype, copy=False) for x in (rewards, values, next_values))
        not_terminal = (~terminated).astype(dtype)
        not_done = (~(terminated | truncated)).astype(dtype)
        advantages = np.zeros_like(r)

    deltas = r + gamma * not_terminal * nv - v
    trace = gamma * lam * not_done
    running = advantages[0] * 0  # A_T = 0, shape (n_envs,)
    for t in range(shape[0] - 1, -1, -1):
        running = deltas[t] + trace[t] * running
        advantages[t] = running
    return advantages, advantages + v


# ======================================================================== losses
def clipped_surrogate(
    log_prob: torch.Tensor, old_log_prob: torch.Tensor, advantages: torch.Tensor, clip: float
) -> torch.Tensor:
    """PPO's clipped surrogate as a loss: ``-mean(min(rho A, clamp(rho, 1 - clip, 1 + clip) A))``
    with ``rho = exp(log_prob - old_log_prob)``; all inputs ``(B,)``, advantages as given
    (normalise before). Schulman et al. 2017, eq. 7."""
    ratio = torch.exp(log_prob - old_log_prob)
    return -torch.min(ratio * advantages, ratio.clamp(1.0 - clip, 1.0 + clip) * advantages).mean()


def explained_variance(predictions: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """``1 - Var(targets - predictions) / Var(targets)`` (population variances; NaN when the
    targets are constant), as SB3 ``explained_variance`` on the rollout's values and returns.
    A 0-d tensor, so that the caller decides when to sync."""
    var_targets = targets.var(unbiased=False)
    ratio = (targets - predictions).var(unbiased=False) / var_targets
    return torch.where(var_targets == 0, torch.full_like(ratio, float("nan")), 1.0 - ratio)


# ====================================================================== agent
class PPOStep(NamedTuple):
    """What ``PPOAgent.act`` returns for ``n`` envs (numpy, float32)."""

    actions: np.ndarray
    """``(n, act_dim)`` raw actions clipped to [-1, 1]: what the env receives."""
    raw_actions: np.ndarray
    """``(n, act_dim)`` the Gaussian sample itself: what ``PPORollout.raw_actions`` stores."""
    log_probs: np.ndarray
    """``(n,)`` log-density of ``raw_actions`` (not of the clipped ones, as SB3)."""
    values: np.ndarray
    """``(n,)`` V(obs)."""


@dataclass(frozen=True)
class PPORollout:
    """One rollout for ``PPOAgent.update``; numpy arrays or tensors with leading dims ``(T, n)``
    (or already flat ``(N,)``), flattened to ``T * n`` samples."""

    obs: np.ndarray | torch.Tensor
    """``(T, n, obs_dim)`` observations the actions were taken in."""
    raw_actions: np.ndarray | torch.Tensor
    """``(T, n, act_dim)`` unclipped actions (``PPOStep.raw_actions``)."""
    log_probs: np.ndarray | torch.Tensor
    """``(T, n)`` log-probs under the policy that acted (``PPOStep.log_probs``)."""
    advantages: np.ndarray | torch.Tensor
    """``(T, n)`` from ``gae``."""
    returns: np.ndarray | torch.Tensor
    """``(T, n)`` value targets from ``gae``."""
    values: np.ndarray | torch.Tensor
    """``(T, n)`` values at collection (``PPOStep.values``): explained variance only."""


def ppo_loss(
    policy: GaussianActorCritic,
    obs: torch.Tensor,
    raw_actions: torch.Tensor,
    old_log_probs: torch.Tensor,
    advantages: torch.Tensor,
    returns: torch.Tensor,
    clip: float,
    *,
    vf_coef: float,
    ent_coef: float,
    normalize_advantage: bool,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Minibatch loss ``pg + vf_coef * mse(V, returns) - ent_coef * mean(entropy)`` (SB3
    ``PPO.train``, no value clipping) and detached metrics; ``obs`` ``(B, obs_dim)``,
    ``raw_actions`` ``(B, act_dim)``, the rest ``(B,)``."""
    log_prob, entropy, value = policy.evaluate(obs, raw_actions)
    advantages = normalized_advantages(advantages, normalize_advantage)
    policy_loss = clipped_surrogate(log_prob, old_log_probs, advantages, clip)
    value_loss = F.mse_loss(value, returns)
    mean_entropy = entropy.mean()
    loss = policy_loss + vf_coef * value_loss - ent_coef * mean_entropy
    with torch.no_grad():
        log_ratio = log_prob - old_log_probs
        metrics = minibatch_metrics(loss, policy_loss, value_loss, mean_entropy, log_ratio, log_ratio.exp(), clip)
    return loss, metrics


class PPOAgent:
    """PPO with a Gaussian (or gSDE) actor-critic, one Adam over all its parameters.

    ``generator`` (required) drives initialisation, every sampled action and noise matrix and
    every minibatch permutation, so agents built from equally seeded generators act and
    update bit-identically on the same device.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: PPOConfig | None = None,
        device: torch.device | str = "cpu",
        *,
        generator: torch.Generator,
    ) -> None:
        if not isinstance(generator, torch.Generator):
            raise TypeError(f"PPOAgent needs an explicit torch.Generator, got {type(generator).__name__}")
        for name, value in (("obs_dim", obs_dim), ("act_dim", act_dim)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        self.config = config if config is not None else PPOConfig()
        self.device = torch.device(device)
        if generator.device.type != self.device.type:
            raise ConfigError(f"generator is on {generator.device}, the agent on {self.device}; they must match")
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.generator = generator
        c = self.config

        # Built on the meta device, then allocated and initialised from ``generator``: the
        # modules' own default init would draw from (and advance) torch's global RNG.
        with torch.device("meta"):
            policy = StackedGaussianActorCritic(obs_dim, act_dim, c.hidden_units, c.hidden_layers, c.use_sde)
        self.policy = policy.to_empty(device=self.device)
        self.policy.reset_parameters(generator, c.log_std_init)
        self.optimizer = optim.adam(self.policy.parameters(), lr=c.learning_rate, eps=c.adam_eps)
        # The fast path (ppo_grad), where it applies; None: ppo_loss + autograd.
        self._analytic = AnalyticPPOGradient(self.policy) if c.gradient == "analytic" and not c.use_sde else None
        # gSDE state: one noise matrix per env, (n, hidden_units, act_dim), and the number of
        # stochastic ``act`` calls since the last draw point (an update or ``reset_noise``).
        self._sde_noise: torch.Tensor | None = None
        self._sde_step = 0

    # ------------------------------------------------------------------ acting
    def _obs(self, obs: np.ndarray | torch.Tensor, what: str) -> torch.Tensor:
        obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        if obs_t.dim() != 2 or obs_t.shape[1] != self.obs_dim:
            raise ValueError(f"{what} expects obs of shape (n_envs, obs_dim) with obs_dim={self.obs_dim}, got {tuple(obs_t.shape)}")
        return obs_t

    @torch.no_grad()
    def act(self, obs: np.ndarray | torch.Tensor, deterministic: bool = False) -> PPOStep:
        """obs ``(n, obs_dim)`` -> ``PPOStep`` (clipped and raw actions, log-probs, values).

        Stochastic: raw = mean + std * eps, or with gSDE mean + z @ W_env, the noise matrices
        W redrawn on the ``sde_sample_freq`` schedule (and whenever ``n`` changes).
        Deterministic: raw = mean; the gSDE schedule does not advance.
        """
        obs_t = self._obs(obs, "act")
        mean, std, latent, value = self.policy.heads(obs_t)
        if deterministic:
            raw = mean
        elif self.config.use_sde:
            raw = mean + torch.bmm(latent.unsqueeze(1), self._noise_matrices(obs_t.shape[0])).squeeze(1)
        else:
            eps = torch.randn(mean.shape, generator=self.generator, device=self.device, dtype=mean.dtype)
            raw = mean + std * eps
        log_prob = gaussian_log_prob(raw, mean, std)
        raw_np = raw.cpu().numpy()
        return PPOStep(np.clip(raw_np, -1.0, 1.0), raw_np, log_prob.cpu().numpy(), value.cpu().numpy())

    @torch.no_grad()
    def value(self, obs: np.ndarray | torch.Tensor) -> np.ndarray:
        """obs ``(n, obs_dim)`` -> V(obs) ``(n,)`` float32 (e.g. for ``next_values`` at a
        truncation or after the rollout)."""
        return self.policy.value(self._obs(obs, "value")).cpu().numpy()

    def reset_noise(self) -> None:
        """Redraw the gSDE noise matrices at the next stochastic ``act`` and restart the
        ``sde_sample_freq`` count there (SB3 ``reset_noise`` at a rollout's start; ``update``
        does this itself). No-op without gSDE."""
        self._sde_step = 0

    def _noise_matrices(self, n: int) -> torch.Tensor:
        freq = self.config.sde_sample_freq
        redraw = (
            self._sde_noise is None
            or self._sde_noise.shape[0] != n
            or self._sde_step == 0
            or (freq > 0 and self._sde_step % freq == 0)
        )
        if redraw:
            std = self.policy.log_std.exp()  # (hidden, act): W_jk ~ N(0, std_jk)
            eps = torch.randn((n, *std.shape), generator=self.generator, device=self.device, dtype=std.dtype)
            self._sde_noise = std * eps
            self._sde_step = 0
        self._sde_step += 1
        return self._sde_noise  # type: ignore[return-value]

    # --------------------------------------------------------------- advantages
    def compute_gae(
        self,
        rewards: Array,
        values: Array,
        next_values: Array,
        terminated: Array,
        truncated: Array,
    ) -> tuple[Array, Array]:
        """``gae`` with the config's gamma and lambda; with ``truncation_as_terminal`` a
        truncation counts as terminal (no bootstrap), as in B-Pref's fork."""
        c = self.config
        if c.truncation_as_terminal:
            terminated = terminated | truncated
        return gae(rewards, values, next_values, terminated, truncated, c.gamma, c.gae_lambda)

    # ---------------------------------------------------------------- learning
    def _flatten(self, rollout: PPORollout) -> dict[str, torch.Tensor]:
        def tensor(x: np.ndarray | torch.Tensor) -> torch.Tensor:
            return torch.as_tensor(x, dtype=torch.float32, device=self.device)

        obs = tensor(rollout.obs)
        if obs.dim() < 2 or obs.shape[-1] != self.obs_dim:
            raise ValueError(f"PPORollout.obs must have shape (T, n, obs_dim) with obs_dim={self.obs_dim}, got {tuple(obs.shape)}")
        lead = tuple(obs.shape[:-1])
        flat = {"obs": obs.reshape(-1, self.obs_dim)}
        expected = {"raw_actions": (*lead, self.act_dim), "log_probs": lead, "advantages": lead,
                    "returns": lead, "values": lead}
        for name, shape in expected.items():
            x = tensor(getattr(rollout, name))
            if tuple(x.shape) != shape:
                raise ValueError(f"PPORollout.{name} has shape {tuple(x.shape)}, expected {shape} (obs is {tuple(obs.shape)})")
            flat[name] = x.reshape(-1, self.act_dim) if name == "raw_actions" else x.reshape(-1)
        return flat

    def update(self, rollout: PPORollout, epochs: int | None = None, clip: float | None = None) -> dict[str, float]:
        """``epochs`` (default ``n_epochs``) passes over the flattened rollout in minibatches of
        ``batch_size`` (a fresh permutation from the generator each epoch; the last minibatch
        of a pass may be smaller, as SB3), one Adam step each after clipping the global grad
        norm to ``max_grad_norm``; the gradient by hand or by autograd as ``config.gradient``
        says. ``clip`` defaults to ``clip_range`` (the loop passes
        ``config.clip_at(progress)`` for B-Pref's decay).

        Returns ``train/*`` metrics: loss terms, entropy, approx_kl and clip_fraction averaged
        over all minibatches; explained_variance of the rollout's values against its returns;
        the clip, the mean ``exp(log_std)`` and the number of epochs. One host sync.
        """
        c = self.config
        epochs = c.n_epochs if epochs is None else epochs
        clip = c.clip_range if clip is None else clip
        if not isinstance(epochs, int) or isinstance(epochs, bool) or epochs < 1:
            raise ValueError(f"update: epochs must be a positive integer, got {epochs!r}")
        if not 0 <= clip < 1:
            raise ValueError(f"update: clip must be in [0, 1), got {clip!r}")
        data = self._flatten(rollout)
        n = data["obs"].shape[0]
        if n == 0:
            raise ValueError("update: the rollout is empty")
        params = list(self.policy.parameters())
        names: list[str] = []
        total: torch.Tensor | None = None
        minibatches = 0
        fields = ("obs", "raw_actions", "log_probs", "advantages", "returns")
        coefs = {"vf_coef": c.vf_coef, "ent_coef": c.ent_coef, "normalize_advantage": c.normalize_advantage}
        for _ in range(epochs):
            order = torch.randperm(n, generator=self.generator, device=self.device)
            # One gather per field and epoch; each minibatch is then a contiguous slice (a view)
            # of the shuffled copy: the same samples as indexing ``order[start:end]`` each time.
            shuffled = [data[name][order] for name in fields]
            for start in range(0, n, c.batch_size):
                batch = (x[start : start + c.batch_size] for x in shuffled)
                if self._analytic is not None:
                    loss, metrics = self._analytic.loss_and_grad(*batch, clip, **coefs)
                    self._analytic.clip_grad_norm_(c.max_grad_norm)
                else:
                    loss, metrics = ppo_loss(self.policy, *batch, clip, **coefs)
                    self.optimizer.zero_grad(set_to_none=True)
                    loss.backward()
                    optim.clip_grad_norm_(params, c.max_grad_norm)
                self.optimizer.step()
                names = names or list(metrics)
                stacked = torch.stack(list(metrics.values()))  # one add per minibatch, not one per metric
                total = stacked if total is None else total + stacked
                minibatches += 1
        # The std changed: gSDE noise drawn before the update no longer matches it (SB3 redraws
        # at every rollout start).
        self.reset_noise()
        assert total is not None
        metrics = dict(zip(names, total / minibatches, strict=True))
        metrics["train/explained_variance"] = explained_variance(data["values"], data["returns"])
        metrics["train/std"] = self.policy.log_std.detach().exp().mean()
        values = torch.stack([v.reshape(()) for v in metrics.values()]).tolist()  # the one sync
        result = dict(zip(metrics.keys(), values, strict=True))
        result["train/clip_range"] = float(clip)
        result["train/epochs"] = float(epochs)
        return result

    def reset_value_head(self) -> None:
        """Re-initialise only the final value Linear (orthogonal, gain 1, bias 0) from the
        generator, as B-Pref ``policy.reset_value()`` when the unsupervised phase ends: the
        value trunk, the policy, ``log_std`` and the Adam state (moments of the head included,
        which B-Pref also keeps) are untouched. The new weights are written in place, so the
        optimiser still holds them."""
        self.policy.reset_value_head(self.generator)

    # -------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict[str, object]:
        """Networks, optimiser, generator and gSDE noise state (live tensors, like
        ``nn.Module.state_dict``: save or deep-copy it before training on)."""
        return {
            "policy": self.policy.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "sde_noise": self._sde_noise,
            "sde_step": self._sde_step,
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Restore everything ``state_dict`` holds; the next ``act``/``update`` equal the saved
        agent's."""
        # Optimizer.load_state_dict keeps same-device tensors by reference: copy, or the two
        # agents would share (and both mutate) the Adam moments.
        state = copy.deepcopy(state)
        policy_state = state["policy"]
        if any(key.startswith("policy_trunk.") for key in policy_state):  # type: ignore[union-attr]
            policy_state = stacked_state_from_reference(policy_state)  # type: ignore[arg-type]
        self.policy.load_state_dict(policy_state)  # type: ignore[arg-type]
        self.optimizer.load_state_dict(state["optimizer"])  # type: ignore[arg-type]
        # A checkpoint loaded with map_location=cuda moves the state tensor there, but every
        # generator (CUDA ones too) takes its state as a CPU ByteTensor.
        self.generator.set_state(state["generator"].cpu())  # type: ignore[union-attr]
        noise = state["sde_noise"]
        self._sde_noise = None if noise is None else noise.to(self.device)  # type: ignore[union-attr]
        self._sde_step = int(state["sde_step"])  # type: ignore[arg-type]
