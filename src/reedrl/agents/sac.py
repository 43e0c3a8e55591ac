"""Soft Actor-Critic as B-Pref runs it (pytorch_sac lineage), with explicit randomness.

One ``update`` = critic step, then (every ``actor_update_every``) actor and temperature steps
on the same batch with a fresh policy sample, then (every ``critic_target_update_every``) a
Polyak update of the target critic -- pytorch_sac ``SACAgent.update``. The losses are pure
functions; the agent owns the optimisers.

Work not done compared with pytorch_sac, with identical results: the critic target is computed
under ``no_grad``; the actor loss back-propagates into the actor only (``backward(inputs=...)``),
so the critic's weight gradients, which pytorch_sac computes and then zeroes before its next
critic step, are never formed; the twin critic is one batched ``EnsembleMLP``.
"""

from __future__ import annotations

import copy
import functools
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from reedrl.agents.actor import SquashedGaussianActor, orthogonal_init_
from reedrl.data.transitions import TransitionBatch
from reedrl.errors import ConfigError
from reedrl.nn import EnsembleMLP, optim


@dataclass(frozen=True)
class SACConfig:
    """SAC hyper-parameters. Defaults: B-Pref's DMC walker run (SPEC.md "PEBBLE (SAC)")."""

    hidden_units: int = 1024
    """Units per hidden layer, actor and critic (SPEC.md: DMC 2 x 1024; MetaWorld 256)."""
    hidden_layers: int = 2
    """Hidden layers, actor and critic (SPEC.md: DMC 2; MetaWorld 3)."""
    batch_size: int = 1024
    """Transitions per update: Paper T3's MetaWorld 1024 (the DMC preset sets Paper T3's 512);
    B-Pref the other way round, DMC 1024 and MetaWorld 512 (SPEC.md)."""
    actor_lr: float = 5e-4
    """Actor Adam learning rate (SPEC.md: walker 5e-4, cheetah 1e-3, quadruped 1e-4, MetaWorld 3e-4)."""
    critic_lr: float = 5e-4
    """Critic Adam learning rate (SPEC.md, as ``actor_lr``)."""
    alpha_lr: float = 1e-4
    """Temperature Adam learning rate (SPEC.md / B-Pref ``alpha_lr``)."""
    init_temperature: float = 0.1
    """Initial entropy temperature alpha (SPEC.md / B-Pref)."""
    discount: float = 0.99
    """Discount gamma (SPEC.md / B-Pref)."""
    tau: float = 0.005
    """Polyak rate of the target critic (SPEC.md / B-Pref ``critic_tau``)."""
    critic_target_update_every: int = 2
    """Target update period in updates (SPEC.md / B-Pref ``critic_target_update_frequency``)."""
    actor_update_every: int = 1
    """Actor and temperature update period (SPEC.md / B-Pref ``actor_update_frequency``)."""
    log_std_min: float = -5.0
    """Lower bound of the policy log-std (SPEC.md / B-Pref ``log_std_bounds``)."""
    log_std_max: float = 2.0
    """Upper bound of the policy log-std (SPEC.md / B-Pref ``log_std_bounds``)."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam betas of all three optimisers (SPEC.md / B-Pref ``*_betas``)."""
    learnable_temperature: bool = True
    """Tune alpha towards the target entropy -|A| (B-Pref ``learnable_temperature``)."""

    def __post_init__(self) -> None:
        for name in ("hidden_units", "batch_size", "critic_target_update_every", "actor_update_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"sac.{name} must be a positive integer, got {value!r}")
        if not isinstance(self.hidden_layers, int) or self.hidden_layers < 0:
            raise ConfigError(f"sac.hidden_layers must be a non-negative integer, got {self.hidden_layers!r}")
        for name in ("actor_lr", "critic_lr", "alpha_lr", "init_temperature"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"sac.{name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.discount <= 1:
            raise ConfigError(f"sac.discount must be in [0, 1], got {self.discount}")
        if not 0 < self.tau <= 1:
            raise ConfigError(f"sac.tau must be in (0, 1], got {self.tau}")
        if not self.log_std_min < self.log_std_max:
            raise ConfigError(f"sac.log_std_min ({self.log_std_min}) must be below sac.log_std_max ({self.log_std_max})")
        if len(self.betas) != 2 or not all(0 <= b < 1 for b in self.betas):
            raise ConfigError(f"sac.betas must be two numbers in [0, 1), got {self.betas}")


# ====================================================================== losses
def critic_loss(
    batch: TransitionBatch,
    actor: SquashedGaussianActor,
    critic: EnsembleMLP,
    critic_target: EnsembleMLP,
    alpha: torch.Tensor,
    discount: float,
    generator: torch.Generator,
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Soft Bellman error summed over the twin critics (pytorch_sac ``update_critic``).

    target = r + not_terminated * discount * (min_j Q'_j(s', a') - alpha * log pi(a'|s')), a' ~ pi(s').
    """
    with torch.no_grad():
        next_actions, next_log_prob = actor.sample(batch.next_obs, generator)
        target_q = critic_target(torch.cat([batch.next_obs, next_actions], dim=-1)).amin(dim=0)  # (B, 1)
        target = batch.rewards + batch.not_terminated * discount * (target_q - alpha * next_log_prob)
    q = critic(torch.cat([batch.obs, batch.actions], dim=-1))  # (2, B, 1)
    # mean over the batch per member, summed over members = mse(Q1) + mse(Q2).
    loss = (q - target).square().mean(dim=(1, 2)).sum()
    return loss, {"train/critic_loss": loss.detach(), "train/q": q.detach().mean(), "train/target_q": target.mean()}


def actor_loss(
    obs: torch.Tensor, actor: SquashedGaussianActor, critic: EnsembleMLP, alpha: torch.Tensor, generator: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """mean(alpha * log pi(a|s) - min_j Q_j(s, a)), a ~ pi(s) reparameterised. Returns
    (loss, log_prob ``(B, 1)`` for the temperature loss, metrics)."""
    actions, log_prob = actor.sample(obs, generator)
    q = critic(torch.cat([obs, actions], dim=-1)).amin(dim=0)  # (B, 1)
    loss = (alpha * log_prob - q).mean()
    return loss, log_prob, {"train/actor_loss": loss.detach(), "train/entropy": -log_prob.detach().mean()}


def temperature_loss(log_alpha: torch.Tensor, log_prob: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """B-Pref: mean(alpha * (-log_prob - target_entropy)), gradient through alpha only."""
    return (log_alpha.exp() * (-log_prob.detach() - target_entropy)).mean()


# ==================================================================== FLOPs
def mlp_matmul_flops(widths: list[int], batch: int, *, forward: bool = True, weight_grad: bool = False,
                     input_grad: bool = False, first_input_grad: bool = False) -> int:
    """Matmul FLOPs (2 per multiply-add) of an MLP with layer widths ``[in, h1, ..., out]``.

    Each layer ``i`` costs ``2 * batch * w_i * w_{i+1}`` per pass: forward, weight gradient
    (``x^T g``) and input gradient (``g W^T``). ``input_grad`` counts the input gradient of
    every layer but the first; ``first_input_grad`` adds the first layer's (needed when the
    network's input, e.g. a policy action, requires grad).
    """
    per_layer = [2 * batch * a * b for a, b in zip(widths[:-1], widths[1:], strict=True)]
    total = sum(per_layer) * (int(forward) + int(weight_grad))
    if input_grad:
        total += sum(per_layer[1:])
    if first_input_grad:
        total += per_layer[0]
    return total


def sac_update_flops(
    obs_dim: int, act_dim: int, config: SACConfig, *, batch_size: int | None = None, actor_update: bool = True
) -> int:
    """Matmul FLOPs of one ``SACAgent.update`` (elementwise work, Adam and reductions excluded).

    With ``A`` = actor widths ``[obs, h.., 2 act]``, ``C`` = critic widths ``[obs + act, h.., 1]``
    (two members), ``F(W)`` = forward matmul FLOPs of widths ``W`` at batch ``B``:

    - critic target (no grad): ``F(A) + 2 F(C)``
    - critic step: ``2 F(C)`` forward + ``2 F(C)`` weight grads + ``2 (F(C) - F(C_1))`` input
      grads (none into the data), where ``F(C_1)`` is the first layer's share;
    - actor step (when ``actor_update``): ``F(A)`` + ``2 F(C)`` forward, ``2 F(C)`` critic
      input grads (all layers: the action needs one), ``F(A)`` actor weight grads,
      ``F(A) - F(A_1)`` actor input grads.

    Walker (24 obs, 6 act), 2 x 1024, batch 1024: 35.27e9 FLOPs (15.47e9 of them the actor
    step); 2 x 256, batch 256: 0.593e9.
    """
    batch = config.batch_size if batch_size is None else batch_size
    hidden = [config.hidden_units] * config.hidden_layers
    actor_widths = [obs_dim, *hidden, 2 * act_dim]
    critic_widths = [obs_dim + act_dim, *hidden, 1]
    flops = mlp_matmul_flops(actor_widths, batch) + 2 * mlp_matmul_flops(critic_widths, batch)
    flops += 2 * mlp_matmul_flops(critic_widths, batch, weight_grad=True, input_grad=True)
    if actor_update:
        flops += mlp_matmul_flops(actor_widths, batch, weight_grad=True, input_grad=True)
        flops += 2 * mlp_matmul_flops(critic_widths, batch, input_grad=True, first_input_grad=True)
    return flops


# ==================================================================== agent
# In-place ReLU: the preceding (baddbmm/addmm) backward needs only its inputs, and ReLU's own
# backward needs only its output, so overwriting saves one activation-sized buffer per layer.
_inplace_relu = functools.partial(nn.ReLU, inplace=True)


class SACAgent:
    """SAC with a squashed-Gaussian actor and a twin critic (one 2-member ``EnsembleMLP``).

    ``generator`` (required) drives initialisation and every sampled action, so two agents
    built from equally seeded generators act and update bit-identically on the same device.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: SACConfig | None = None,
        device: torch.device | str = "cpu",
        *,
        generator: torch.Generator,
    ) -> None:
        if not isinstance(generator, torch.Generator):
            raise TypeError(f"SACAgent needs an explicit torch.Generator, got {type(generator).__name__}")
        for name, value in (("obs_dim", obs_dim), ("act_dim", act_dim)):
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        self.config = config if config is not None else SACConfig()
        self.device = torch.device(device)
        if generator.device.type != self.device.type:
            raise ConfigError(f"generator is on {generator.device}, the agent on {self.device}; they must match")
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.generator = generator
        c = self.config

        # Built on the meta device, then allocated and initialised from ``generator``: the
        # modules' own default init would draw from (and advance) torch's global RNG.
        with torch.device("meta"):
            actor = SquashedGaussianActor(obs_dim, act_dim, c.hidden_units, c.hidden_layers, c.log_std_min, c.log_std_max)
            critic = EnsembleMLP(2, obs_dim + act_dim, 1, c.hidden_units, c.hidden_layers, activation=_inplace_relu)
        self.actor = actor.to_empty(device=self.device)
        orthogonal_init_(self.actor, generator)
        self.critic = critic.to_empty(device=self.device)
        self.critic_target = copy.deepcopy(self.critic)
        self.critic_target.requires_grad_(False)
        self.log_alpha = torch.tensor(math.log(c.init_temperature), device=self.device, requires_grad=True)
        self.actor_optimizer = optim.adam(self.actor.parameters(), lr=c.actor_lr, betas=c.betas)
        self.alpha_optimizer = optim.adam([self.log_alpha], lr=c.alpha_lr, betas=c.betas)
        self.reset_critic()

    @property
    def target_entropy(self) -> float:
        """-|A| (SPEC.md / B-Pref ``target_entropy = -action_dim``)."""
        return -float(self.act_dim)

    @property
    def alpha(self) -> torch.Tensor:
        """Current temperature exp(log_alpha), scalar tensor."""
        return self.log_alpha.exp()

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """obs ``(obs_dim,)`` or ``(B, obs_dim)`` -> action ``(act_dim,)`` or ``(B, act_dim)`` in [-1, 1]."""
        obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        single = obs_t.dim() == 1
        if single:
            obs_t = obs_t.unsqueeze(0)
        if obs_t.dim() != 2 or obs_t.shape[1] != self.obs_dim:
            raise ValueError(f"act expects obs of shape (obs_dim,) or (B, obs_dim) with obs_dim={self.obs_dim}, got {obs.shape}")
        action = self.actor.mode(obs_t) if deterministic else self.actor.sample(obs_t, self.generator)[0]
        # tanh can round to exactly +-1 in float32; the clamp documents the contract.
        action = action.clamp_(-1.0, 1.0).cpu().numpy()
        return action[0] if single else action

    # ---------------------------------------------------------------- learning
    def update(self, batch: TransitionBatch, step: int, *, return_metrics: bool = True) -> dict[str, float]:
        """One SAC update on ``batch``; returns ``train/*`` metrics (one host sync) or ``{}``
        when ``return_metrics`` is False. ``step`` drives the schedules only: the actor updates
        when ``step % actor_update_every == 0``, the target when ``step %
        critic_target_update_every == 0`` (the loop passes the environment step, and the reset
        updates' own index, as B-Pref does)."""
        self._check_batch(batch)
        c = self.config
        alpha = self.log_alpha.detach().exp()

        loss, metrics = critic_loss(batch, self.actor, self.critic, self.critic_target, alpha, c.discount, self.generator)
        self.critic_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_optimizer.step()

        if step % c.actor_update_every == 0:
            loss, log_prob, actor_metrics = actor_loss(batch.obs, self.actor, self.critic, alpha, self.generator)
            self.actor_optimizer.zero_grad(set_to_none=True)
            # Gradients into the actor only: the critic's would be discarded (see module doc).
            loss.backward(inputs=list(self.actor.parameters()))
            self.actor_optimizer.step()
            metrics.update(actor_metrics)
            if c.learnable_temperature:
                alpha_loss = temperature_loss(self.log_alpha, log_prob, self.target_entropy)
                self.alpha_optimizer.zero_grad(set_to_none=True)
                alpha_loss.backward()
                self.alpha_optimizer.step()
                metrics["train/alpha_loss"] = alpha_loss.detach()
            metrics["train/alpha"] = self.log_alpha.detach().exp()

        if step % c.critic_target_update_every == 0:
            self.soft_update_target()

        if not return_metrics:
            return {}
        values = torch.stack([v.reshape(()) for v in metrics.values()]).tolist()
        return dict(zip(metrics.keys(), values, strict=True))

    @torch.no_grad()
    def soft_update_target(self) -> None:
        """target <- tau * online + (1 - tau) * target, one multi-tensor kernel."""
        target = list(self.critic_target.parameters())
        torch._foreach_lerp_(target, list(self.critic.parameters()), self.config.tau)

    def reset_critic(self) -> None:
        """New critic weights, target = copy of them, fresh critic optimiser; actor and alpha
        untouched (PEBBLE after the unsupervised phase, B-Pref ``reset_critic``)."""
        orthogonal_init_(self.critic, self.generator)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_optimizer = optim.adam(self.critic.parameters(), lr=self.config.critic_lr, betas=self.config.betas)

    def _check_batch(self, batch: TransitionBatch) -> None:
        b = batch.obs.shape[0]
        expected = {
            "obs": (b, self.obs_dim),
            "actions": (b, self.act_dim),
            "rewards": (b, 1),
            "next_obs": (b, self.obs_dim),
            "not_terminated": (b, 1),
        }
        for name, shape in expected.items():
            if tuple(getattr(batch, name).shape) != shape:
                raise ValueError(f"TransitionBatch.{name} has shape {tuple(getattr(batch, name).shape)}, expected {shape}")

    # -------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict[str, object]:
        """Networks, target, optimisers, log_alpha and generator state (live tensors, like
        ``nn.Module.state_dict``: save or deep-copy it before training on)."""
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "alpha_optimizer": self.alpha_optimizer.state_dict(),
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Restore everything ``state_dict`` holds; the next ``update`` equals the saved agent's."""
        # Optimizer.load_state_dict keeps same-device tensors by reference: copy, or the two
        # agents would share (and both mutate) the Adam moments.
        state = copy.deepcopy(state)
        self.actor.load_state_dict(state["actor"])  # type: ignore[arg-type]
        self.critic.load_state_dict(state["critic"])  # type: ignore[arg-type]
        self.critic_target.load_state_dict(state["critic_target"])  # type: ignore[arg-type]
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])  # type: ignore[arg-type]
        self.actor_optimizer.load_state_dict(state["actor_optimizer"])  # type: ignore[arg-type]
        self.critic_optimizer.load_state_dict(state["critic_optimizer"])  # type: ignore[arg-type]
        self.alpha_optimizer.load_state_dict(state["alpha_optimizer"])  # type: ignore[arg-type]
        # A checkpoint loaded with map_location=cuda moves the state tensor there, but every
        # generator (CUDA ones too) takes its state as a CPU ByteTensor.
        self.generator.set_state(state["generator"].cpu())  # type: ignore[union-attr]
