"""The learned reward r_hat(s, a): an ensemble of member networks evaluated as one module.

The members are one batched network (``reedrl.nn.EnsembleMLP``: one ``baddbmm`` per layer),
never a Python loop over members. The member architecture is chosen by name from
:data:`REWARD_NETWORKS`; a network maps ``obs (E, N, obs_dim)``, ``actions (E, N, act_dim)``
to ``(E, N)`` per-member rewards, so REED's state-action-fusion network (separate state and
action encoders whose weights an auxiliary task shares) plugs in as one more registry entry.

Observations are states ``(obs_dim,)`` or, with ``RewardModelConfig.obs = "pixels"``, uint8
frames ``(C, H, W)`` (paper Sec. 5, image observations): the SAF network then encodes them with
the listing's conv encoder, and every method below that takes ``obs`` takes frames instead.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np
import torch
from torch import nn

from reedrl.data.segments import SegmentPairs, Segments
from reedrl.errors import ConfigError, lookup
from reedrl.nn import EnsembleLinear, EnsembleMLP
from reedrl.rewards.config import RewardModelConfig
from reedrl.rewards.layers import reset_ensemble_linear_, row_shards, sharded_forward
from reedrl.rewards.saf import SAFRewardNetwork


# --------------------------------------------------------------------------- member networks
@runtime_checkable
class RewardNetwork(Protocol):
    """E member reward networks as one module.

    ``forward(obs (E, N, obs_dim), actions (E, N, act_dim)) -> (E, N)``; member e sees slice e.
    ``reset_parameters(generator)`` draws every parameter from ``generator`` only.
    """

    num_members: int

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor: ...

    def reset_parameters(self, generator: torch.Generator) -> None: ...


class BaseRewardNetwork(nn.Module):
    """PEBBLE's reward net: concat(s, a) -> L x (Linear H, LeakyReLU) -> Linear 1 -> tanh.

    SPEC.md "Reward model"; paper architecture table (Base Reward: 3 x 256, final tanh).
    """

    def __init__(self, obs_dim: int, act_dim: int, config: RewardModelConfig) -> None:
        super().__init__()
        self.num_members = config.ensemble_size
        # In-place activation: the baddbmm output it overwrites is not needed by backward
        # (LeakyReLU's gradient is recoverable from its output when the slope is > 0).
        inplace = config.negative_slope > 0
        activation = functools.partial(nn.LeakyReLU, config.negative_slope, inplace=inplace)
        self.mlp = EnsembleMLP(
            config.ensemble_size,
            obs_dim + act_dim,
            1,
            config.hidden_units,
            config.hidden_layers,
            activation,
            nn.Tanh,
        )

    def forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """obs ``(E, N, obs_dim)``, actions ``(E, N, act_dim)`` -> rewards ``(E, N)`` in (-1, 1)."""
        x = torch.cat([obs, actions], dim=-1)
        shards = row_shards(self.num_members, x.shape[1], x.device)
        return sharded_forward(self.mlp.layers, x, shards).squeeze(-1)

    def reset_parameters(self, generator: torch.Generator) -> None:
        for module in self.modules():
            if isinstance(module, EnsembleLinear):
                reset_ensemble_linear_(module, generator)


ObsShape = int | tuple[int, ...]
"""A state width ``obs_dim`` or a frame shape ``(C, H, W)``."""

RewardNetworkFactory = Callable[[ObsShape, int, RewardModelConfig], nn.Module]


def _base_network(obs: ObsShape, act_dim: int, config: RewardModelConfig) -> nn.Module:
    if not isinstance(obs, int):
        raise ConfigError(f"reward.network=base takes state observations, got shape {obs}")
    return BaseRewardNetwork(obs, act_dim, config)


def _saf_network(obs: ObsShape, act_dim: int, config: RewardModelConfig) -> nn.Module:
    if config.obs == "state":
        if not isinstance(obs, int):
            raise ConfigError(f"reward.obs=state takes a state width, got shape {obs}")
        return SAFRewardNetwork(obs, act_dim, config)
    from reedrl.nn.conv import EnsembleConvEncoder, imagenet_normalization

    channels, height, width = _frame_shape(obs)
    encoder = EnsembleConvEncoder(
        config.ensemble_size,
        channels,
        config.image_channels,
        config.state_embed_size,
        image_size=height,
        generator=None,  # drawn by the network's reset_parameters (make_reward_network)
        normalize=imagenet_normalization(channels) if config.normalize_frames else None,
    )
    return SAFRewardNetwork(channels * height * width, act_dim, config, state_encoder=encoder)


def _frame_shape(obs: ObsShape) -> tuple[int, int, int]:
    if isinstance(obs, int) or len(obs) != 3 or obs[1] != obs[2]:
        raise ConfigError(f"reward.obs=pixels takes square frames (C, H, H), got {obs}")
    return (int(obs[0]), int(obs[1]), int(obs[2]))


REWARD_NETWORKS: dict[str, RewardNetworkFactory] = {
    "base": _base_network,
    "saf": _saf_network,
}
"""Member architectures by name: ``factory(obs, act_dim, config) -> RewardNetwork``, ``obs`` the
state width or (``config.obs="pixels"``) the frame shape ``(C, H, W)``."""


def make_reward_network(
    name: str,
    obs_dim: ObsShape,
    act_dim: int,
    config: RewardModelConfig,
    generator: torch.Generator,
    device: torch.device | str = "cpu",
) -> nn.Module:
    """Build the registered network ``name`` with every parameter drawn from ``generator``.

    The module is built on the meta device (so constructing it reads no global RNG), then
    materialised on the generator's device, initialised from the generator and moved to
    ``device``. Two calls with equally seeded generators give identical networks on any device.
    """
    if not isinstance(generator, torch.Generator):
        raise TypeError(
            f"make_reward_network needs an explicit torch.Generator, got {type(generator).__name__}"
        )
    factory = lookup(REWARD_NETWORKS, "reward network", name)
    with torch.device("meta"):
        network = factory(obs_dim, act_dim, config)
    if not isinstance(network, RewardNetwork):
        raise TypeError(
            f"reward network {name!r} does not implement forward/reset_parameters/num_members"
        )
    network.to_empty(device=generator.device)
    network.reset_parameters(generator)
    return network.to(device)


# --------------------------------------------------------------------------- the ensemble
class RewardEnsemble(nn.Module):
    """r_hat(s, a) = mean over E members (SPEC.md "Reward model"), plus per-member views.

    Torch methods (``members_forward``, ``segment_returns``) keep gradients for trainers;
    numpy methods (``predict``, ``predict_members``, ``predict_segment_returns``,
    ``preference_probabilities``) run without gradients in chunks, for relabelling and
    query selection.

    ``obs_dim`` is the state width, or the frame shape ``(C, H, W)`` when ``config.obs`` is
    ``"pixels"``: "obs" below then means uint8 frames (float frames in [0, 1] work too), moved
    to the device as uint8 and scaled there, one batch at a time.
    """

    def __init__(
        self,
        obs_dim: ObsShape,
        act_dim: int,
        config: RewardModelConfig,
        device: torch.device | str,
        generator: torch.Generator,
        network: nn.Module | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(generator, torch.Generator):
            raise TypeError(
                f"RewardEnsemble needs an explicit torch.Generator, got {type(generator).__name__}"
            )
        if config.obs == "pixels":
            self.obs_shape: tuple[int, ...] = _frame_shape(obs_dim)
        elif not isinstance(obs_dim, int) or obs_dim < 1:
            raise ConfigError(f"obs_dim: reward.obs=state takes a positive state width, got {obs_dim!r}")
        else:
            self.obs_shape = (obs_dim,)
        if not isinstance(act_dim, int) or act_dim < 1:
            raise ConfigError(f"act_dim: must be a positive integer, got {act_dim!r}")
        self.act_dim, self.config = act_dim, config
        self.device = torch.device(device)
        if network is None:
            network = make_reward_network(
                config.network, obs_dim, act_dim, config, generator, self.device
            )
        elif getattr(network, "num_members", None) != config.ensemble_size:
            raise ConfigError(
                f"reward.ensemble_size: {config.ensemble_size} but the given network has "
                f"{getattr(network, 'num_members', None)} members"
            )
        self.network = network.to(self.device)

    @property
    def num_members(self) -> int:
        return self.config.ensemble_size

    @property
    def observes_frames(self) -> bool:
        """True when the model reads frames (``config.obs == "pixels"``), not states."""
        return self.config.obs == "pixels"

    @property
    def obs_dim(self) -> int:
        """Numbers in one observation (the state width; C * H * W for frames)."""
        return math.prod(self.obs_shape)

    def segment_obs(self, segments: Segments) -> np.ndarray:
        """What this model scores in ``segments``: their frames (pixels) or their states."""
        if not self.observes_frames:
            return segments.obs
        if segments.frames is None:
            raise ConfigError("reward.obs=pixels: these segments carry no frames")
        return segments.frames

    # ------------------------------------------------------------------ torch (differentiable)
    def members_forward(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Per-member rewards ``(E, N)`` for obs ``(E, N, *obs_shape)`` or ``(N, *obs_shape)``.

        A batch without the member axis is shown to every member (broadcast, no copy; the conv
        encoder takes shared frames as they are).
        """
        num, dims = self.num_members, len(self.obs_shape)
        shared = obs.dim() == 1 + dims
        if shared and not self.observes_frames:
            obs = obs.unsqueeze(0).expand(num, -1, -1)
        if actions.dim() == 2:
            actions = actions.unsqueeze(0).expand(num, -1, -1)
        rows = obs.shape[0] if shared and self.observes_frames else obs.shape[1]
        assert tuple(obs.shape[-dims:]) == self.obs_shape and obs.dim() in (1 + dims, 2 + dims), (
            tuple(obs.shape), self.obs_shape
        )
        assert shared or obs.shape[0] == num, tuple(obs.shape)
        assert actions.shape == (num, rows, self.act_dim), (
            tuple(obs.shape),
            tuple(actions.shape),
        )
        return self.network(obs, actions)

    def segment_returns(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Summed predicted reward per segment and member: ``(E, C)``.

        obs ``(E, C, l, *obs_shape)`` (member e scores its own segments) or
        ``(C, l, *obs_shape)`` (every member scores the same ones); actions likewise.
        """
        dims = len(self.obs_shape)
        if obs.dim() == 2 + dims:
            obs, actions = (
                obs.unsqueeze(0).expand(self.num_members, *obs.shape),
                actions.unsqueeze(0).expand(self.num_members, -1, -1, -1),
            )
        num, count, length = obs.shape[:3]
        rewards = self.members_forward(
            obs.reshape(num, count * length, *self.obs_shape),
            actions.reshape(num, count * length, -1),
        )
        return rewards.reshape(num, count, length).sum(dim=-1)

    # ------------------------------------------------------------------ numpy (no gradient)
    def predict(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """r_hat = mean over members: obs ``(N, *obs_shape)``, actions ``(N, act_dim)`` -> ``(N,)`` float32."""
        return self._chunked(obs, actions, members=False)

    def predict_members(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Per-member rewards ``(E, N)`` float32 (RUNE's bonus is their std)."""
        return self._chunked(obs, actions, members=True)

    def predict_segment_returns(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Per-member segment returns ``(E, C)`` float32 for obs ``(C, l, *obs_shape)``, actions ``(C, l, act_dim)``."""
        self._check_obs(obs, 2)
        _check_array("actions", actions, 3, self.act_dim)
        count, length = obs.shape[:2]
        if actions.shape[:2] != (count, length):
            raise ConfigError(f"actions: shape {actions.shape} does not match obs {obs.shape}")
        flat = self.predict_members(
            obs.reshape(count * length, *self.obs_shape), actions.reshape(count * length, -1)
        )
        return flat.reshape(self.num_members, count, length).sum(axis=-1, dtype=np.float32)

    def preference_probabilities(self, pairs: SegmentPairs) -> np.ndarray:
        """P(first segment preferred) per member, ``(E, C)`` float32: sigmoid(R1 - R2) (Bradley-Terry)."""
        returns_1 = self.predict_segment_returns(self.segment_obs(pairs.first), pairs.first.actions)
        returns_2 = self.predict_segment_returns(self.segment_obs(pairs.second), pairs.second.actions)
        # sigmoid(x) = (1 + tanh(x / 2)) / 2 never overflows.
        return (0.5 * (1.0 + np.tanh(0.5 * (returns_1 - returns_2)))).astype(np.float32)

    def _chunked(self, obs: np.ndarray, actions: np.ndarray, members: bool) -> np.ndarray:
        self._check_obs(obs, 1)
        _check_array("actions", actions, 2, self.act_dim)
        if actions.shape[0] != obs.shape[0]:
            raise ConfigError(f"actions: {actions.shape[0]} rows but obs has {obs.shape[0]}")
        count = obs.shape[0]
        chunk = self.config.frame_chunk_size if self.observes_frames else self.config.predict_chunk_size
        # Frames travel as uint8 (4x fewer bytes) and become floats on the device.
        obs_dtype = torch.uint8 if obs.dtype == np.uint8 else torch.float32
        out = np.empty((self.num_members, count) if members else (count,), dtype=np.float32)
        was_training = self.training
        self.eval()  # a future member network with normalisation layers must predict in eval mode
        try:
            with torch.inference_mode():
                for start in range(0, count, chunk):
                    stop = min(start + chunk, count)
                    o = torch.as_tensor(obs[start:stop], dtype=obs_dtype, device=self.device)
                    a = torch.as_tensor(
                        actions[start:stop], dtype=torch.float32, device=self.device
                    )
                    rewards = self.members_forward(o, a)
                    if members:
                        out[:, start:stop] = rewards.cpu().numpy()
                    else:
                        out[start:stop] = rewards.mean(dim=0).cpu().numpy()
        finally:
            self.train(was_training)
        return out

    def _check_obs(self, obs: np.ndarray, lead: int) -> None:
        """obs must be ``(*lead dims, *obs_shape)``; frames uint8 or float."""
        if (
            not isinstance(obs, np.ndarray)
            or obs.ndim != lead + len(self.obs_shape)
            or tuple(obs.shape[lead:]) != self.obs_shape
        ):
            shape = getattr(obs, "shape", type(obs).__name__)
            raise ConfigError(
                f"obs: expected a {lead + len(self.obs_shape)}-d array ending in {self.obs_shape}, got {shape}"
            )


def _check_array(name: str, array: np.ndarray, ndim: int, last: int) -> None:
    if not isinstance(array, np.ndarray) or array.ndim != ndim or array.shape[-1] != last:
        shape = getattr(array, "shape", type(array).__name__)
        raise ConfigError(
            f"{name}: expected a {ndim}-d array with last dimension {last}, got {shape}"
        )
