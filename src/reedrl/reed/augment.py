"""Weak and strong image augmentations for the image-augmentation SSL ablation, as batch ops.

The REED paper (appendix "Image Aug. Task Details", table "Data Augmentation hyper-parameters
for PEBBLE+SSL as specified in MOSAIC") lists, each applied with probability rho:

=====================  =================================  =================================
op                     weak                               strong
=====================  =================================  =================================
colour jitter          rho 0.01                           rho 0.01
random grayscale       --                                 rho 0.01
horizontal flip        --                                 rho 0.01
Gaussian blur          --                                 sigma U[0.1, 2.0], rho 0.01
random resized crop    scale [0.7, 1.0], ratio 1.8        scale [0.6, 1.0], ratio 1.8
normalisation          ImageNet mean/std                  ImageNet mean/std
=====================  =================================  =================================

Choices the table leaves open (each a config field, documented there):

- Jitter strengths: the table gives only rho; we use the SimCLR / MoCo-v2 ``ColorJitter``
  strengths (brightness, contrast, saturation 0.4, hue 0.1), applied in that fixed order
  (torchvision shuffles the order per call).
- Crop aspect ratio: MOSAIC's frames are 100x180 (aspect 1.8), so its ratio 1.8 keeps the
  frame's own aspect. On our square 50x50 frames a literal 1.8 cannot be met at scale >= 0.56
  and torchvision would fall back to a fixed centre crop, so ``crop_ratio`` here is *relative
  to the frame's aspect* and defaults to 1.0 (the same meaning as MOSAIC's 1.8). Crops are
  sub-pixel (continuous top/left/size, bilinear resize back to H x W) instead of torchvision's
  integer boxes, and a box that would not fit is clamped to the frame instead of redrawn.
- Blur kernel: 5x5 (SimCLR's ~10% of the image side), reflect padding, as torchvision pads.
- Normalisation is not an augmentation: the ablation normalises the raw and the augmented view
  alike ("Normalize Images: True" for both models), so it is the separate
  :func:`normalize_frames`; the augmentations keep frames in [0, 1].

All ops take float frames ``(N, C, H, W)`` in [0, 1], C = 3 (RGB) or 1 (grayscale: saturation,
hue and grayscale are then the identity), and draw every random number from an explicit
``torch.Generator`` (each call makes the same draws whatever the probabilities, so a seed fixes
the result).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from reedrl.errors import ConfigError
from reedrl.nn.conv import IMAGENET_MEAN, IMAGENET_STD

LUMA_WEIGHTS = (0.299, 0.587, 0.114)
"""ITU-R BT.601 luma, as ``reedrl.envs.pixels`` and torchvision's ``rgb_to_grayscale``."""



@dataclass(frozen=True)
class AugmentConfig:
    """One augmentation set; all-zero probabilities and a full-frame crop give the identity."""

    jitter_prob: float = 0.0
    """Probability of colour jitter per frame (paper table: 0.01 weak and strong)."""
    brightness: float = 0.4
    """Brightness factor drawn from U[1 - b, 1 + b] (SimCLR/MoCo-v2 strength; paper gives none)."""
    contrast: float = 0.4
    """Contrast factor from U[1 - c, 1 + c] (SimCLR/MoCo-v2 strength; paper gives none)."""
    saturation: float = 0.4
    """Saturation factor from U[1 - s, 1 + s] (SimCLR/MoCo-v2 strength; paper gives none)."""
    hue: float = 0.1
    """Hue shift from U[-h, h] of the hue circle (SimCLR/MoCo-v2 strength; paper gives none)."""
    grayscale_prob: float = 0.0
    """Probability of converting to grayscale (paper table: strong 0.01)."""
    flip_prob: float = 0.0
    """Probability of a horizontal flip (paper table: strong 0.01)."""
    blur_prob: float = 0.0
    """Probability of a Gaussian blur (paper table: strong 0.01)."""
    blur_sigma: tuple[float, float] = (0.1, 2.0)
    """Blur sigma range in pixels, drawn uniformly (paper table: strong [0.1, 2.0])."""
    blur_kernel_size: int = 5
    """Odd blur kernel side (SimCLR: ~10% of the image side; paper gives none)."""
    crop_scale: tuple[float, float] = (1.0, 1.0)
    """Crop area as a fraction of the frame (paper table: weak [0.7, 1.0], strong [0.6, 1.0])."""
    crop_ratio: tuple[float, float] = (1.0, 1.0)
    """Crop aspect range relative to the frame's aspect (paper's 1.8 on MOSAIC's 100x180
    frames = 1.0 here; see the module docstring)."""

    def __post_init__(self) -> None:
        for name in ("jitter_prob", "grayscale_prob", "flip_prob", "blur_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        for name in ("brightness", "contrast", "saturation"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.hue <= 0.5:
            raise ConfigError(f"hue must be in [0, 0.5], got {self.hue}")
        low, high = self.blur_sigma
        if not 0.0 < low <= high:
            raise ConfigError(f"blur_sigma must satisfy 0 < min <= max, got {self.blur_sigma}")
        if self.blur_kernel_size <= 0 or self.blur_kernel_size % 2 == 0:
            raise ConfigError(f"blur_kernel_size must be odd and positive, got {self.blur_kernel_size}")
        low, high = self.crop_scale
        if not 0.0 < low <= high <= 1.0:
            raise ConfigError(f"crop_scale must satisfy 0 < min <= max <= 1, got {self.crop_scale}")
        low, high = self.crop_ratio
        if not 0.0 < low <= high:
            raise ConfigError(f"crop_ratio must satisfy 0 < min <= max, got {self.crop_ratio}")


WEAK_AUGMENT = AugmentConfig(jitter_prob=0.01, crop_scale=(0.7, 1.0))
"""Paper table "Data Augmentation hyper-parameters", weak augmentations."""
STRONG_AUGMENT = AugmentConfig(
    jitter_prob=0.01,
    grayscale_prob=0.01,
    flip_prob=0.01,
    blur_prob=0.01,
    blur_sigma=(0.1, 2.0),
    crop_scale=(0.6, 1.0),
)
"""Paper table "Data Augmentation hyper-parameters", strong augmentations."""


# ---------------------------------------------------------------------- random pipelines
def weak_augment(frames: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """The paper's weak set: ``(N, C, H, W)`` in [0, 1] -> same shape, in [0, 1]."""
    return augment(frames, WEAK_AUGMENT, generator)


def strong_augment(frames: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """The paper's strong set: ``(N, C, H, W)`` in [0, 1] -> same shape, in [0, 1]."""
    return augment(frames, STRONG_AUGMENT, generator)


def augment(frames: torch.Tensor, config: AugmentConfig, generator: torch.Generator) -> torch.Tensor:
    """Jitter, grayscale, flip, blur, resized crop (the table's order), each op per frame.

    ``frames (N, C, H, W)`` float in [0, 1] -> same shape and dtype, in [0, 1].
    """
    _check_frames(frames)
    if not isinstance(generator, torch.Generator):
        raise ConfigError("augment needs a torch.Generator (explicit randomness)")
    n, _, height, width = frames.shape

    def uniform(low: float, high: float, *shape: int) -> torch.Tensor:
        draw = torch.rand((n, *shape), generator=generator, device=generator.device)
        return (low + (high - low) * draw).to(device=frames.device, dtype=frames.dtype)

    def chosen(prob: float) -> torch.Tensor:
        return uniform(0.0, 1.0) < prob  # (N,) bool

    # Every draw is made unconditionally so a seed fixes all parameters, whatever the config.
    jitter = chosen(config.jitter_prob)
    brightness = uniform(1 - config.brightness, 1 + config.brightness)
    contrast = uniform(1 - config.contrast, 1 + config.contrast)
    saturation = uniform(1 - config.saturation, 1 + config.saturation)
    hue = uniform(-config.hue, config.hue)
    gray, flip, blur = chosen(config.grayscale_prob), chosen(config.flip_prob), chosen(config.blur_prob)
    sigma = uniform(*config.blur_sigma)
    area = uniform(*config.crop_scale) * (height * width)
    log_ratio = uniform(math.log(config.crop_ratio[0]), math.log(config.crop_ratio[1]))
    top_fraction, left_fraction = uniform(0.0, 1.0), uniform(0.0, 1.0)

    x = frames
    one = torch.ones_like(brightness)
    # Frames not chosen get the op's neutral parameter (factor 1, shift 0): no branching.
    x = adjust_brightness(x, torch.where(jitter, brightness, one))
    x = adjust_contrast(x, torch.where(jitter, contrast, one))
    x = adjust_saturation(x, torch.where(jitter, saturation, one))
    x = adjust_hue(x, torch.where(jitter, hue, torch.zeros_like(hue)))
    x = torch.where(gray[:, None, None, None], to_grayscale(x), x)
    x = torch.where(flip[:, None, None, None], hflip(x), x)
    x = torch.where(blur[:, None, None, None], gaussian_blur(x, sigma, config.blur_kernel_size), x)

    ratio = torch.exp(log_ratio) * (width / height)  # relative to the frame's own aspect
    crop_width = torch.sqrt(area * ratio).clamp(max=width)
    crop_height = torch.sqrt(area / ratio).clamp(max=height)
    top = top_fraction * (height - crop_height)
    left = left_fraction * (width - crop_width)
    return resized_crop(x, top, left, crop_height, crop_width)


def normalize_frames(
    frames: torch.Tensor,
    mean: tuple[float, ...] = IMAGENET_MEAN,
    std: tuple[float, ...] = IMAGENET_STD,
) -> torch.Tensor:
    """``(x - mean) / std`` per channel: ``(N, C, H, W)`` -> same; ``len(mean) == C``."""
    if len(mean) != frames.shape[1] or len(std) != frames.shape[1]:
        raise ConfigError(
            f"mean/std need one value per channel ({frames.shape[1]}), got {len(mean)}/{len(std)}"
        )
    mean_t = torch.tensor(mean, dtype=frames.dtype, device=frames.device)[None, :, None, None]
    std_t = torch.tensor(std, dtype=frames.dtype, device=frames.device)[None, :, None, None]
    return (frames - mean_t) / std_t


# ---------------------------------------------------------------------- deterministic ops
def _luma(x: torch.Tensor) -> torch.Tensor:
    """``(N, C, H, W)`` -> ``(N, 1, H, W)`` luma (the frame itself when C = 1)."""
    if x.shape[1] == 1:
        return x
    weights = torch.tensor(LUMA_WEIGHTS, dtype=x.dtype, device=x.device)
    return torch.einsum("nchw,c->nhw", x, weights)[:, None]


def _per_frame(values: torch.Tensor) -> torch.Tensor:
    return values[:, None, None, None]


def adjust_brightness(x: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
    """Scale intensities by ``factor (N,)`` (1 = identity), clipped to [0, 1]."""
    return (x * _per_frame(factor)).clamp(0.0, 1.0)


def adjust_contrast(x: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
    """Blend with the frame's mean luma by ``factor (N,)`` (1 = identity), clipped to [0, 1]."""
    mean = _luma(x).mean(dim=(1, 2, 3), keepdim=True)
    factor = _per_frame(factor)
    return (factor * x + (1.0 - factor) * mean).clamp(0.0, 1.0)


def adjust_saturation(x: torch.Tensor, factor: torch.Tensor) -> torch.Tensor:
    """Blend with the pixel's luma by ``factor (N,)`` (1 = identity, 0 = gray), clipped."""
    factor = _per_frame(factor)
    return (factor * x + (1.0 - factor) * _luma(x)).clamp(0.0, 1.0)


def adjust_hue(x: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """Rotate hue by ``shift (N,)`` turns (0 = identity) in HSV space; C = 1 frames unchanged."""
    if x.shape[1] == 1:
        return x
    red, green, blue = x.unbind(1)
    value, _ = x.max(dim=1)
    delta = value - x.min(dim=1).values
    safe_delta = torch.where(delta > 0, delta, torch.ones_like(delta))
    hue6 = torch.where(
        value == red,
        torch.remainder((green - blue) / safe_delta, 6.0),
        torch.where(value == green, (blue - red) / safe_delta + 2.0, (red - green) / safe_delta + 4.0),
    )
    hue6 = torch.where(delta > 0, hue6, torch.zeros_like(hue6))
    hue6 = torch.remainder(hue6 + 6.0 * shift[:, None, None], 6.0)
    saturation = torch.where(value > 0, delta / torch.where(value > 0, value, 1.0), 0.0)
    # HSV -> RGB: channel(n) = V - V S clamp(min(k, 4 - k), 0, 1), k = (n + 6H) mod 6.
    offsets = torch.tensor([5.0, 3.0, 1.0], dtype=x.dtype, device=x.device)[None, :, None, None]
    k = torch.remainder(offsets + hue6[:, None], 6.0)
    ramp = torch.minimum(k, 4.0 - k).clamp(0.0, 1.0)
    return (value[:, None] * (1.0 - saturation[:, None] * ramp)).clamp(0.0, 1.0)


def to_grayscale(x: torch.Tensor) -> torch.Tensor:
    """Luma in every channel (keeps C, like torchvision's ``RandomGrayscale``)."""
    return _luma(x).expand_as(x)


def hflip(x: torch.Tensor) -> torch.Tensor:
    """Mirror left-right."""
    return x.flip(-1)


def gaussian_blur(x: torch.Tensor, sigma: torch.Tensor, kernel_size: int) -> torch.Tensor:
    """Separable Gaussian blur, ``sigma (N,)`` pixels, odd ``kernel_size``, reflect padding."""
    n, channels, height, width = x.shape
    radius = kernel_size // 2
    offsets = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (offsets[None, :] / sigma[:, None]) ** 2)  # (N, K)
    kernel = (kernel / kernel.sum(dim=1, keepdim=True)).repeat_interleave(channels, dim=0)
    # One grouped conv over all N*C planes, each with its frame's kernel.
    planes = F.pad(x.reshape(1, n * channels, height, width), (radius,) * 4, mode="reflect")
    planes = F.conv2d(planes, kernel[:, None, None, :], groups=n * channels)
    planes = F.conv2d(planes, kernel[:, None, :, None], groups=n * channels)
    return planes.reshape(n, channels, height, width)


def resized_crop(
    x: torch.Tensor,
    top: torch.Tensor,
    left: torch.Tensor,
    height: torch.Tensor,
    width: torch.Tensor,
) -> torch.Tensor:
    """Crop box ``(top, left, height, width)`` (each ``(N,)``, pixels, may be fractional),
    resized bilinearly back to the frame's size. The full box (0, 0, H, W) is the identity;
    (0, 1, H, W) shifts the content one pixel left (the new right column repeats the edge)."""
    n, _, frame_height, frame_width = x.shape

    def sample_coords(start: torch.Tensor, size: torch.Tensor, frame_size: int) -> torch.Tensor:
        """(N, out) grid_sample coords in [-1, 1] of the box's output pixel centres."""
        centres = torch.arange(frame_size, dtype=x.dtype, device=x.device) + 0.5
        # Pixel-index coordinates (pixel k's centre at k), kept between the box's first and
        # last pixel centres: as if the box were cut out first and then resized with edge
        # clamping, so no pixel outside the box bleeds in.
        index = start[:, None] + centres[None, :] * (size / frame_size)[:, None] - 0.5
        index = torch.minimum(torch.maximum(index, start[:, None]), (start + size - 1.0)[:, None])
        return (2.0 * index + 1.0) / frame_size - 1.0

    xs = sample_coords(left, width, frame_width)  # (N, W)
    ys = sample_coords(top, height, frame_height)  # (N, H)
    grid = torch.stack(
        (xs[:, None, :].expand(n, frame_height, frame_width),
         ys[:, :, None].expand(n, frame_height, frame_width)),
        dim=-1,
    )
    out = F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return out.clamp(0.0, 1.0)


def _check_frames(frames: torch.Tensor) -> None:
    if frames.dim() != 4 or frames.shape[1] not in (1, 3) or not frames.is_floating_point():
        raise ValueError(
            f"frames must be float (N, C, H, W) with C in (1, 3), got {frames.dtype} "
            f"{tuple(frames.shape)}"
        )
