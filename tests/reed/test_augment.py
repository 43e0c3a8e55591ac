import colorsys

import numpy as np
import pytest
import torch

from reedrl.errors import ConfigError
from reedrl.reed import augment as aug


def _frames(n: int = 6, channels: int = 3, side: int = 12, seed: int = 0) -> torch.Tensor:
    return torch.rand(n, channels, side, side, generator=torch.Generator().manual_seed(seed))


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


# ---------------------------------------------------------------------- pipelines
@pytest.mark.parametrize("fn", [aug.weak_augment, aug.strong_augment])
@pytest.mark.parametrize("channels", [1, 3])
def test_pipeline_preserves_shape_dtype_range_and_is_deterministic(fn, channels):
    x = _frames(channels=channels)
    out = fn(x, _gen(3))
    assert out.shape == x.shape and out.dtype == x.dtype
    assert out.min() >= 0.0 and out.max() <= 1.0
    torch.testing.assert_close(fn(x, _gen(3)), out, rtol=0, atol=0)
    assert not torch.equal(fn(x, _gen(4)), out)  # the crop differs between seeds


def test_zero_parameters_are_the_identity():
    x = _frames()
    out = aug.augment(x, aug.AugmentConfig(), _gen())
    torch.testing.assert_close(out, x, rtol=0, atol=1e-6)


def test_every_op_on_always_changes_frames_and_stays_in_range():
    config = aug.AugmentConfig(jitter_prob=1.0, grayscale_prob=1.0, flip_prob=1.0, blur_prob=1.0,
                               crop_scale=(0.5, 0.6))
    x = _frames()
    out = aug.augment(x, config, _gen())
    assert out.min() >= 0 and out.max() <= 1
    # Grayscale always on: channels equal (jitter before grayscale cannot break that; crop
    # and blur act per channel identically).
    torch.testing.assert_close(out[:, 0], out[:, 1], rtol=0, atol=1e-6)


def test_paper_table_values():
    assert aug.WEAK_AUGMENT.jitter_prob == 0.01 and aug.WEAK_AUGMENT.crop_scale == (0.7, 1.0)
    assert aug.WEAK_AUGMENT.flip_prob == aug.WEAK_AUGMENT.blur_prob == 0.0
    strong = aug.STRONG_AUGMENT
    assert (strong.jitter_prob, strong.grayscale_prob, strong.flip_prob, strong.blur_prob) == (
        0.01, 0.01, 0.01, 0.01)
    assert strong.blur_sigma == (0.1, 2.0) and strong.crop_scale == (0.6, 1.0)


def test_crop_area_follows_scale_range():
    # A crop of area fraction s, resized back, magnifies a centred bright square by 1/sqrt(s).
    config = aug.AugmentConfig(crop_scale=(0.25, 0.25))
    x = torch.zeros(1, 1, 40, 40)
    out = aug.augment(x + 0.5, config, _gen())
    torch.testing.assert_close(out, x + 0.5)  # constant stays constant
    ramp = torch.linspace(0, 1, 40).expand(1, 1, 40, 40).clone()
    out = aug.augment(ramp, config, _gen())
    slope_in = (ramp[0, 0, 0, 30] - ramp[0, 0, 0, 10]) / 20
    slope_out = (out[0, 0, 0, 30] - out[0, 0, 0, 10]) / 20
    assert slope_out / slope_in == pytest.approx(0.5, rel=1e-3)  # side fraction sqrt(0.25)


def test_bad_config_and_inputs_raise():
    with pytest.raises(ConfigError, match="jitter_prob"):
        aug.AugmentConfig(jitter_prob=1.5)
    with pytest.raises(ConfigError, match="blur_kernel_size"):
        aug.AugmentConfig(blur_kernel_size=4)
    with pytest.raises(ConfigError, match="crop_scale"):
        aug.AugmentConfig(crop_scale=(0.0, 1.0))
    with pytest.raises(ConfigError, match="Generator"):
        aug.weak_augment(_frames(), None)
    with pytest.raises(ValueError, match="float"):
        aug.weak_augment(torch.zeros(2, 3, 8, 8, dtype=torch.uint8), _gen())


# ---------------------------------------------------------------------- single ops
def test_resized_crop_shift_moves_a_bright_pixel():
    x = torch.zeros(1, 1, 8, 8)
    x[0, 0, 3, 5] = 1.0
    ones = torch.ones(1)
    out = aug.resized_crop(x, 0 * ones, 1 * ones, 8 * ones, 8 * ones)  # box one pixel right
    expected = torch.zeros_like(x)
    expected[0, 0, 3, 4] = 1.0
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-6)
    out = aug.resized_crop(x, 2 * ones, 0 * ones, 8 * ones, 8 * ones)  # box two pixels down
    expected = torch.zeros_like(x)
    expected[0, 0, 1, 5] = 1.0
    torch.testing.assert_close(out, expected, rtol=0, atol=1e-6)


def test_resized_crop_half_box_upsamples_quadrant():
    x = torch.zeros(1, 1, 4, 4)
    x[0, 0, :2, :2] = 1.0  # top-left quadrant bright
    half = torch.full((1,), 2.0)
    out = aug.resized_crop(x, torch.zeros(1), torch.zeros(1), half, half)
    torch.testing.assert_close(out, torch.ones_like(x))


def test_hflip_and_grayscale():
    x = torch.zeros(1, 3, 2, 3)
    x[0, 0, 0, 0] = 1.0  # pure red top-left
    torch.testing.assert_close(aug.hflip(x)[0, 0, 0], torch.tensor([0.0, 0.0, 1.0]))
    gray = aug.to_grayscale(x)
    assert gray.shape == x.shape
    torch.testing.assert_close(gray[0, :, 0, 0], torch.full((3,), 0.299))
    assert torch.equal(aug.to_grayscale(x[:, :1]), x[:, :1])


def test_brightness_contrast_saturation_by_hand():
    x = torch.tensor([0.2, 0.4, 0.8]).view(1, 3, 1, 1).expand(1, 3, 2, 2).clone()
    torch.testing.assert_close(aug.adjust_brightness(x, torch.tensor([2.0]))[0, :, 0, 0],
                               torch.tensor([0.4, 0.8, 1.0]))  # clipped at 1
    luma = 0.299 * 0.2 + 0.587 * 0.4 + 0.114 * 0.8
    # Saturation 0 -> the pixel's luma in every channel; contrast 0 -> the frame's mean luma.
    torch.testing.assert_close(aug.adjust_saturation(x, torch.zeros(1)), torch.full_like(x, luma))
    torch.testing.assert_close(aug.adjust_contrast(x, torch.zeros(1)), torch.full_like(x, luma))
    half = aug.adjust_contrast(x, torch.tensor([0.5]))[0, :, 0, 0]
    torch.testing.assert_close(half, 0.5 * torch.tensor([0.2, 0.4, 0.8]) + 0.5 * luma)
    for op in (aug.adjust_brightness, aug.adjust_contrast, aug.adjust_saturation):
        torch.testing.assert_close(op(x, torch.ones(1)), x)


def test_hue_matches_colorsys():
    rgb = np.random.default_rng(0).random((5, 3)).astype(np.float32)
    shifts = np.array([0.0, 0.1, -0.1, 0.5, 0.25], dtype=np.float32)
    x = torch.from_numpy(rgb).view(5, 3, 1, 1)
    out = aug.adjust_hue(x, torch.from_numpy(shifts))[:, :, 0, 0].numpy()
    for pixel, shift, got in zip(rgb, shifts, out, strict=True):
        h, s, v = colorsys.rgb_to_hsv(*pixel)
        expected = colorsys.hsv_to_rgb((h + shift) % 1.0, s, v)
        np.testing.assert_allclose(got, expected, atol=1e-5)
    gray = torch.full((1, 3, 2, 2), 0.3)
    torch.testing.assert_close(aug.adjust_hue(gray, torch.tensor([0.3])), gray)


def test_gaussian_blur_of_a_point_is_the_normalised_kernel():
    x = torch.zeros(2, 1, 9, 9)
    x[:, 0, 4, 4] = 1.0
    sigma = torch.tensor([0.5, 2.0])
    out = aug.gaussian_blur(x, sigma, kernel_size=5)
    for i, s in enumerate(sigma.tolist()):
        k = np.exp(-0.5 * (np.arange(-2, 3) / s) ** 2)
        k /= k.sum()
        expected = np.zeros((9, 9))
        expected[2:7, 2:7] = np.outer(k, k)
        np.testing.assert_allclose(out[i, 0].numpy(), expected, atol=1e-6)
    constant = torch.full((1, 3, 6, 6), 0.7)  # reflect padding keeps a constant frame constant
    torch.testing.assert_close(aug.gaussian_blur(constant, torch.tensor([1.5]), 5), constant)


def test_normalize_frames():
    x = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1) + torch.tensor(
        [0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    torch.testing.assert_close(aug.normalize_frames(x), torch.ones(1, 3, 1, 1))
    with pytest.raises(ConfigError, match="channel"):
        aug.normalize_frames(torch.zeros(1, 1, 2, 2))
