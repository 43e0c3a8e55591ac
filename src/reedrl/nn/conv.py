"""Ensemble of conv state encoders for image observations, all members in one conv call per layer.

Per member, the REED paper's image state encoder (``build_spr_network`` listing, appendix; the
same as the SSL image-augmentation network's): 3 x (Conv2d 3x3 stride 1, ReLU, MaxPool2d 2),
flatten, Linear(conv_out, embed), LeakyReLU(0.01). The E members' channels are stacked and the
convolutions grouped (``groups=E``), so member e only ever sees its own channels.

Optional input normalisation ``(x - mean) / std`` per channel after the [0, 1] scaling: the
image-augmentation ablation's reward model normalises its frames with the ImageNet statistics
(paper table "Image Augmentation hyper-parameters": Normalize Images True), REED does not
(pixels "scaled to the range [0.0, 1.0]", paper App. "Train Hyper-parameters").
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from reedrl.errors import ConfigError

_KERNEL = 3  # listing: nn.Conv2d(..., 3, stride=1)
_POOL = 2  # listing: nn.MaxPool2d(2, 2)
_NUM_CONV = 3  # listing: three conv blocks
_LEAKY_SLOPE = 1e-2  # listing: nn.LeakyReLU(negative_slope=1e-2)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
"""Paper table "Data Augmentation hyper-parameters": Normalization mu (RGB)."""
IMAGENET_STD = (0.229, 0.224, 0.225)
"""Paper table "Data Augmentation hyper-parameters": Normalization sigma (RGB)."""


def imagenet_normalization(channels: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``(mean, std)`` per channel: ImageNet's for RGB; for one (grayscale) channel their
    BT.601 luma-weighted averages (ours: the paper normalised RGB frames only)."""
    if channels == 3:
        return IMAGENET_MEAN, IMAGENET_STD
    if channels == 1:
        weights = (0.299, 0.587, 0.114)
        return (
            (sum(w * m for w, m in zip(weights, IMAGENET_MEAN, strict=True)),),
            (sum(w * s for w, s in zip(weights, IMAGENET_STD, strict=True)),),
        )
    raise ConfigError(f"frame normalisation needs 1 or 3 channels, got {channels}")


def conv_output_size(image_size: int, num_layers: int = _NUM_CONV) -> int:
    """Side of the feature map after ``num_layers`` (valid 3x3 conv, 2x2 floor pool): 50 -> 4."""
    side = image_size
    for _ in range(num_layers):
        side = (side - _KERNEL + 1) // _POOL
    return side


class EnsembleConvEncoder(nn.Module):
    """``num_members`` conv encoders of square frames ``(in_channels, image_size, image_size)``.

    Input ``(E, N, C, H, W)`` (one batch per member) or ``(N, C, H, W)`` (shared by all members),
    uint8 (scaled to [0, 1] here, on the input's device) or float in [0, 1] (used as given)
    -> output ``(E, N, embed_size)``. ``normalize=(mean, std)`` (one value per channel) then
    standardises the [0, 1] input. Each member is initialised like ``nn.Conv2d`` /
    ``nn.Linear`` (uniform +-1/sqrt(fan_in)) from ``generator``; ``generator=None`` leaves the
    weights uninitialised, for an owner that builds on the meta device and calls
    :meth:`reset_parameters` itself (``reedrl.rewards.make_reward_network``).
    """

    def __init__(
        self,
        num_members: int,
        in_channels: int,
        hidden_channels: int,
        embed_size: int,
        image_size: int = 50,
        *,
        generator: torch.Generator | None,
        normalize: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
    ) -> None:
        super().__init__()
        for field, value in (
            ("num_members", num_members),
            ("in_channels", in_channels),
            ("hidden_channels", hidden_channels),
            ("embed_size", embed_size),
        ):
            if value <= 0:
                raise ConfigError(f"{field} must be positive, got {value}")
        side = conv_output_size(image_size)
        if side <= 0:
            raise ConfigError(f"image_size {image_size} is too small for three conv+pool blocks")
        self.num_members, self.in_channels = num_members, in_channels
        self.hidden_channels, self.embed_size, self.image_size = hidden_channels, embed_size, image_size
        self.conv_out_size = hidden_channels * side * side
        width = num_members * hidden_channels
        # Grouped-conv weights: member e owns output channels [e*hidden, (e+1)*hidden).
        self.conv_weights = nn.ParameterList(
            [nn.Parameter(torch.empty(width, in_channels, _KERNEL, _KERNEL))]
            + [
                nn.Parameter(torch.empty(width, hidden_channels, _KERNEL, _KERNEL))
                for _ in range(_NUM_CONV - 1)
            ]
        )
        self.conv_biases = nn.ParameterList(
            [nn.Parameter(torch.empty(width)) for _ in range(_NUM_CONV)]
        )
        # Same layout as EnsembleLinear, (E, in, out) and (E, 1, out), for one baddbmm.
        self.linear_weight = nn.Parameter(torch.empty(num_members, self.conv_out_size, embed_size))
        self.linear_bias = nn.Parameter(torch.empty(num_members, 1, embed_size))
        if normalize is not None:
            mean, std = (tuple(float(v) for v in values) for values in normalize)
            if len(mean) != in_channels or len(std) != in_channels or min(std) <= 0:
                raise ConfigError(
                    f"normalize: need {in_channels} means and {in_channels} positive stds, got {normalize}"
                )
            normalize = (mean, std)
        # Python floats, not buffers: nothing to initialise after a meta-device build.
        self.normalize = normalize
        if generator is not None:
            self.reset_parameters(generator)

    @torch.no_grad()
    def reset_parameters(self, generator: torch.Generator) -> None:
        """Redraw every member's weights from ``generator`` (nn.Conv2d/nn.Linear's default law)."""
        if not isinstance(generator, torch.Generator):
            raise ConfigError("reset_parameters needs a torch.Generator (explicit randomness)")
        for weight, bias in zip(self.conv_weights, self.conv_biases, strict=True):
            bound = 1.0 / math.sqrt(weight.shape[1] * _KERNEL * _KERNEL)
            _uniform_(weight, bound, generator)
            _uniform_(bias, bound, generator)
        bound = 1.0 / math.sqrt(self.conv_out_size)
        _uniform_(self.linear_weight, bound, generator)
        _uniform_(self.linear_bias, bound, generator)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        shape = (self.in_channels, self.image_size, self.image_size)
        if frames.dim() == 4:
            shared = True
        elif frames.dim() == 5 and frames.shape[0] == self.num_members:
            shared = False
        else:
            raise ValueError(
                f"frames must be (N, *{shape}) or ({self.num_members}, N, *{shape}), "
                f"got {tuple(frames.shape)}"
            )
        if tuple(frames.shape[-3:]) != shape:
            raise ValueError(f"frames must end in {shape}, got {tuple(frames.shape)}")
        x = frames.float() / 255.0 if frames.dtype == torch.uint8 else frames.float()
        if self.normalize is not None:
            mean, std = (torch.tensor(v, dtype=x.dtype, device=x.device) for v in self.normalize)
            x = (x - mean[:, None, None]) / std[:, None, None]
        num = x.shape[-4]
        if shared:
            x = _cpu_channels_last(x)
            # Every member sees the same input: one ungrouped conv to all E*hidden outputs is
            # the same as stacking E copies and grouping, without the copies.
            x = F.conv2d(x, self.conv_weights[0], self.conv_biases[0])
        else:
            # (E, N, C, H, W) -> (N, E*C, H, W): channel group e is member e's frames.
            x = x.transpose(0, 1).reshape(num, self.num_members * self.in_channels, *shape[1:])
            x = _cpu_channels_last(x)
            x = F.conv2d(x, self.conv_weights[0], self.conv_biases[0], groups=self.num_members)
        # ReLU and max commute (ReLU is monotone), so pooling first gives the listing's
        # MaxPool(ReLU(conv)) exactly, with the ReLU on a quarter of the values.
        x = F.relu(F.max_pool2d(x, _POOL))
        for weight, bias in zip(self.conv_weights[1:], self.conv_biases[1:], strict=True):
            x = F.relu(F.max_pool2d(F.conv2d(x, weight, bias, groups=self.num_members), _POOL))
        # (N, E*hidden, h, w) -> (E, N, hidden*h*w), flattened per member as torch.flatten would.
        x = x.reshape(num, self.num_members, self.conv_out_size).transpose(0, 1)
        x = torch.baddbmm(self.linear_bias, x, self.linear_weight)
        return F.leaky_relu(x, _LEAKY_SLOPE)

    def extra_repr(self) -> str:
        return (
            f"members={self.num_members}, in_channels={self.in_channels}, "
            f"hidden_channels={self.hidden_channels}, embed={self.embed_size}, "
            f"image_size={self.image_size}, normalize={self.normalize is not None}"
        )


def _cpu_channels_last(x: torch.Tensor) -> torch.Tensor:
    """On CPU, NHWC memory: oneDNN's native layout, measured ~2x faster here for these convs
    and pools than NCHW (the layers keep it; values and shapes are unchanged). Accelerators
    keep the default layout (not measured)."""
    return x.contiguous(memory_format=torch.channels_last) if x.device.type == "cpu" else x


def _uniform_(tensor: torch.Tensor, bound: float, generator: torch.Generator) -> None:
    """In place: U(-bound, bound) drawn from ``generator`` (on CPU, then moved: CPU generators
    cannot fill CUDA tensors)."""
    draw = torch.rand(tensor.shape, generator=generator, device=generator.device)
    tensor.copy_((draw * 2.0 - 1.0) * bound)
