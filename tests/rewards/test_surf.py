"""SURF building blocks: temporal crops, pseudo-labels, the masked loss, centre-only labels."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from reedrl.errors import ConfigError
from reedrl.rewards.surf import (
    SURFConfig,
    label_stored_pairs,
    pseudo_labels,
    temporal_crop_masks,
    unlabelled_loss,
)
from reedrl.teachers.synthetic import make_teacher

# ---------------------------------------------------------------------- temporal_crop_masks
STORED, SEGMENT, CROP = 15, 8, 3  # lengths in {5, ..., 11}


@pytest.fixture(scope="module")
def many_crops() -> tuple[np.ndarray, np.ndarray]:
    return temporal_crop_masks(20_000, STORED, SEGMENT, CROP, np.random.default_rng(0))


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(number of True runs, first True index, run length) per row."""
    padded = np.pad(mask.astype(np.int8), ((0, 0), (1, 1)))
    edges = np.diff(padded, axis=1)
    return (edges == 1).sum(axis=1), mask.argmax(axis=1), mask.sum(axis=1)


def test_crop_masks_are_one_contiguous_run_with_a_shared_length(many_crops) -> None:
    mask_1, mask_2 = many_crops
    assert mask_1.shape == mask_2.shape == (20_000, STORED)
    assert mask_1.dtype == mask_2.dtype == np.bool_
    runs_1, _, len_1 = _runs(mask_1)
    runs_2, _, len_2 = _runs(mask_2)
    assert (runs_1 == 1).all() and (runs_2 == 1).all()
    np.testing.assert_array_equal(len_1, len_2)


def test_crop_lengths_cover_exactly_the_inclusive_range(many_crops) -> None:
    lengths = many_crops[0].sum(axis=1)
    values, counts = np.unique(lengths, return_counts=True)
    np.testing.assert_array_equal(values, np.arange(SEGMENT - CROP, SEGMENT + CROP + 1))
    expected = lengths.size / values.size
    assert np.abs(counts - expected).max() < 0.1 * expected


def test_crop_starts_cover_every_fit_and_are_independent(many_crops) -> None:
    mask_1, mask_2 = many_crops
    _, start_1, lengths = _runs(mask_1)
    _, start_2, _ = _runs(mask_2)
    for length in range(SEGMENT - CROP, SEGMENT + CROP + 1):
        rows = lengths == length
        positions = STORED - length + 1  # starts 0..S-L inclusive
        for start in (start_1[rows], start_2[rows]):
            np.testing.assert_array_equal(np.unique(start), np.arange(positions))
        # Every (s1, s2) cell is hit: the two starts are not tied to each other.
        joint = np.zeros((positions, positions), dtype=int)
        np.add.at(joint, (start_1[rows], start_2[rows]), 1)
        assert (joint > 0).all()
        # Within one length (pooled, the shared L correlates the starts' ranges).
        assert abs(np.corrcoef(start_1[rows], start_2[rows])[0, 1]) < 0.1


def test_crop_masks_are_reproducible_from_the_rng() -> None:
    first = temporal_crop_masks(64, STORED, SEGMENT, CROP, np.random.default_rng(7))
    again = temporal_crop_masks(64, STORED, SEGMENT, CROP, np.random.default_rng(7))
    other = temporal_crop_masks(64, STORED, SEGMENT, CROP, np.random.default_rng(8))
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], other[0])


def test_crop_without_slack_covers_everything() -> None:
    mask_1, mask_2 = temporal_crop_masks(3, 6, 6, 0, np.random.default_rng(0))
    assert mask_1.all() and mask_2.all()
    empty_1, _ = temporal_crop_masks(0, 6, 6, 0, np.random.default_rng(0))
    assert empty_1.shape == (0, 6)


def test_crop_arguments_are_validated() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ConfigError, match="stored_len"):
        temporal_crop_masks(4, 10, 8, 3, rng)  # the 11-step crop does not fit
    with pytest.raises(ConfigError, match="crop_range"):
        temporal_crop_masks(4, 20, 3, 3, rng)  # a 0-step crop
    with pytest.raises(ConfigError, match="n_pairs"):
        temporal_crop_masks(-1, 20, 8, 3, rng)
    with pytest.raises(TypeError):
        temporal_crop_masks(4, 20, 8, 3, 0)  # type: ignore[arg-type]


# ---------------------------------------------------------------------- pseudo_labels
def _pair(centre_1: list[float], centre_2: list[float], margin: float = 0.0, w: int = 2):
    """(E, 1, l + 2w) per-step rewards: member e's centre returns sit on one step."""
    members = len(centre_1)
    step_1 = np.zeros((members, 1, 3 + 2 * w))
    step_2 = np.zeros_like(step_1)
    step_1[:, 0, w + 1] = centre_1
    step_2[:, 0, w + 1] = centre_2
    step_2[:, 0, :w] = margin  # the margins only ever favour the second segment
    step_2[:, 0, -w:] = margin
    return step_1, step_2


def test_each_member_gets_its_own_pseudo_label() -> None:
    step_1, step_2 = _pair([10.0, 0.0], [0.0, 10.0])
    labels, keep = pseudo_labels(step_1, step_2, window=2, tau=0.99)
    np.testing.assert_array_equal(labels, [[1.0], [0.0]])
    np.testing.assert_array_equal(keep, [[True], [True]])


def test_threshold_drops_low_confidence_pairs() -> None:
    # max p = sigmoid(|R1 - R2|): 0.731 (d=1), 0.982 (d=4), 0.9933 (d=5), 0.99995 (d=10)
    gaps = np.array([1.0, -4.0, 5.0, -10.0])
    step_1 = np.zeros((1, 4, 5))
    step_1[0, :, 2] = gaps
    labels, keep = pseudo_labels(step_1, np.zeros_like(step_1), window=1, tau=0.99)
    np.testing.assert_array_equal(labels, [[1.0, 0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(keep, [[False, False, True, True]])
    _, keep_loose = pseudo_labels(step_1, np.zeros_like(step_1), window=1, tau=0.7)
    assert keep_loose.all()


def test_pseudo_labels_ignore_the_window_margins() -> None:
    step_1, step_2 = _pair([6.0], [0.0], margin=1e6)
    labels, keep = pseudo_labels(step_1, step_2, window=2, tau=0.99)
    np.testing.assert_array_equal(labels, [[1.0]])
    np.testing.assert_array_equal(keep, [[True]])
    # Without a window the margins are part of the segment and decide.
    labels_all, _ = pseudo_labels(step_1, step_2, window=0, tau=0.99)
    np.testing.assert_array_equal(labels_all, [[0.0]])


def test_pseudo_label_ties_go_to_the_first_segment_unkept() -> None:
    step_1, step_2 = _pair([3.0], [3.0])
    labels, keep = pseudo_labels(step_1, step_2, window=2, tau=0.99)
    np.testing.assert_array_equal(labels, [[1.0]])
    np.testing.assert_array_equal(keep, [[False]])
    _, keep_half = pseudo_labels(step_1, step_2, window=2, tau=0.5)
    np.testing.assert_array_equal(keep_half, [[True]])
    labels_t, keep_t = pseudo_labels(torch.tensor(step_1), torch.tensor(step_2), 2, 0.99)
    assert labels_t.tolist() == [[1.0]] and keep_t.tolist() == [[False]]


def test_torch_pseudo_labels_match_numpy_and_carry_no_gradient() -> None:
    gen = torch.Generator().manual_seed(0)
    step_1 = (torch.randn(3, 16, 9, generator=gen) * 3).requires_grad_()
    step_2 = (torch.randn(3, 16, 9, generator=gen) * 3).requires_grad_()
    labels, keep = pseudo_labels(step_1, step_2, window=2, tau=0.9)
    assert isinstance(labels, torch.Tensor) and not labels.requires_grad
    assert keep.dtype == torch.bool and labels.shape == keep.shape == (3, 16)
    labels_np, keep_np = pseudo_labels(
        step_1.detach().numpy(), step_2.detach().numpy(), window=2, tau=0.9
    )
    np.testing.assert_array_equal(labels.numpy(), labels_np)
    np.testing.assert_array_equal(keep.numpy(), keep_np)


def test_pseudo_label_arguments_are_validated() -> None:
    step = np.zeros((1, 2, 4))
    with pytest.raises(ConfigError, match="window"):
        pseudo_labels(step, step, window=2, tau=0.9)
    with pytest.raises(ConfigError, match="tau"):
        pseudo_labels(step, step, window=1, tau=1.5)
    with pytest.raises(ValueError, match="step_r1"):
        pseudo_labels(step, step[0], window=1, tau=0.9)


# ---------------------------------------------------------------------- unlabelled_loss
def test_unlabelled_loss_keeps_dropped_pairs_in_the_denominator() -> None:
    logits = torch.tensor([[2.0, 0.0], [0.0, 3.0], [1.0, 1.0]], requires_grad=True)
    labels = torch.tensor([1.0, 1.0, 0.0])  # first, first, second
    keep = torch.tensor([True, False, True])
    loss = unlabelled_loss(logits, labels, keep, lambda_u=0.5)
    by_hand = 0.5 * (math.log(1.0 + math.exp(-2.0)) + math.log(2.0)) / 3.0
    assert loss.item() == pytest.approx(by_hand, rel=1e-6)
    classes = torch.tensor([0, 0, 1])  # label 1.0 -> class 0 (first), 0.0 -> class 1
    reference = 0.5 * (F.cross_entropy(logits, classes, reduction="none") * keep).mean()
    assert loss.item() == pytest.approx(reference.item(), rel=1e-6)
    loss.backward()
    assert logits.grad is not None
    assert torch.equal(logits.grad[1], torch.zeros(2))  # the dropped pair gets no gradient
    assert logits.grad[0].abs().sum() > 0 and logits.grad[2].abs().sum() > 0


def test_unlabelled_loss_sums_member_means() -> None:
    gen = torch.Generator().manual_seed(1)
    logits = torch.randn(3, 5, 2, generator=gen)
    labels = (torch.rand(3, 5, generator=gen) > 0.5).float()
    keep = torch.rand(3, 5, generator=gen) > 0.3
    total = unlabelled_loss(logits, labels, keep, lambda_u=2.0)
    per_member = sum(unlabelled_loss(logits[e], labels[e], keep[e], 2.0) for e in range(3))
    assert total.item() == pytest.approx(float(per_member), rel=1e-6)


def test_unlabelled_loss_edge_cases() -> None:
    logits = torch.tensor([[0.5, -0.5], [1.0, 2.0]], requires_grad=True)
    # A dropped pair's label is never read, even when it is nan.
    loss = unlabelled_loss(logits, torch.tensor([1.0, float("nan")]), torch.tensor([True, False]), 1.0)
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(logits.grad).all()
    nothing = unlabelled_loss(logits, np.ones(2), np.zeros(2, dtype=bool), 1.0)
    assert nothing.item() == 0.0
    with pytest.raises(ValueError, match="keep"):
        unlabelled_loss(logits, torch.ones(2), torch.ones(3, dtype=torch.bool), 1.0)
    with pytest.raises(ConfigError, match="lambda_u"):
        unlabelled_loss(logits, torch.ones(2), torch.ones(2, dtype=torch.bool), -1.0)


# ---------------------------------------------------------------------- label_stored_pairs
L, W = 4, 2  # stored segments of 8 steps


def _stored(centre: list[float], margin: list[float]) -> np.ndarray:
    """(N, L + 2W) rewards: each row's centre return on one centre step, margins spread."""
    rewards = np.zeros((len(centre), L + 2 * W))
    rewards[:, W] = centre
    rewards[:, 0] = margin
    rewards[:, -1] = margin
    return rewards


class _Recorder:
    """A teacher that records what it was shown and prefers the first segment."""

    name, costly = "recorder", False

    def __init__(self) -> None:
        self.seen: list[tuple[np.ndarray, np.ndarray]] = []

    def label(self, rewards_1: np.ndarray, rewards_2: np.ndarray) -> np.ndarray:
        self.seen.append((rewards_1, rewards_2))
        return np.ones(len(rewards_1))


def test_teacher_sees_only_the_centre() -> None:
    recorder = _Recorder()
    r1 = np.arange(16.0).reshape(2, 8)
    label_stored_pairs(recorder, r1, -r1, window=W)  # type: ignore[arg-type]
    shown_1, shown_2 = recorder.seen[0]
    np.testing.assert_array_equal(shown_1, r1[:, W : W + L])
    np.testing.assert_array_equal(shown_2, -r1[:, W : W + L])


def test_oracle_labels_stored_pairs_from_the_centre() -> None:
    oracle = make_teacher("oracle", segment_length=L, episode_length=L, seed=0)
    r1 = _stored([5.0, 0.0], [0.0, 0.0])
    r2 = _stored([1.0, 3.0], [1e3, -1e3])  # margins would flip both decisions
    np.testing.assert_array_equal(label_stored_pairs(oracle, r1, r2, window=W), [1.0, 0.0])


def test_skip_and_equal_decisions_use_only_the_centre() -> None:
    # margin = 100 * L / L; thresholds = 0.1 * margin = 10 (B-Pref's adaptive rule).
    skip = make_teacher("skip", segment_length=L, episode_length=L, seed=0)
    equal = make_teacher("equal", segment_length=L, episode_length=L, seed=0)
    for teacher in (skip, equal):
        teacher.update_reference(100.0)
    # Centre returns 2 vs 1: below the skip threshold, 1 apart (equal). Margins of 500 per
    # step on the first segment would lift the full 8-step sums above both thresholds.
    r1 = _stored([2.0, 30.0], [500.0, 0.0])
    r2 = _stored([1.0, 5.0], [0.0, 20.0])  # second pair: full sums 30 vs 45 would flip it
    skip_labels = label_stored_pairs(skip, r1, r2, window=W)
    assert math.isnan(skip_labels[0]) and skip_labels[1] == 1.0
    equal_labels = label_stored_pairs(equal, r1, r2, window=W)
    np.testing.assert_array_equal(equal_labels, [0.5, 1.0])
    # The same teachers on the full stored steps decide differently: the fault avoided.
    full_skip = skip.label(r1, r2)
    assert full_skip[0] == 1.0 and full_skip[1] == 0.0
    np.testing.assert_array_equal(equal.label(r1, r2), [1.0, 0.0])


def test_label_stored_pairs_validates_the_window() -> None:
    oracle = make_teacher("oracle", segment_length=L, episode_length=L, seed=0)
    with pytest.raises(ConfigError, match="window"):
        label_stored_pairs(oracle, np.zeros((1, 4)), np.zeros((1, 4)), window=2)
    with pytest.raises(ValueError, match="r1"):
        label_stored_pairs(oracle, np.zeros((1, 8)), np.zeros((2, 8)), window=2)


# ---------------------------------------------------------------------- SURFConfig
def test_surf_config_defaults_and_helpers() -> None:
    config = SURFConfig()
    assert (config.mu, config.tau, config.lambda_u) == (4, 0.99, 1.0)
    assert (config.window, config.crop_range, config.inv_label_ratio) == (5, 5, 10)
    assert (config.labelled_batch, config.unlabelled_capacity, config.reward_update) == (
        128,
        500_000,
        200,
    )
    assert config.stored_length(50) == 60
    assert config.num_iterations(50) == math.ceil(200 * 50 / 128)
    assert config.num_iterations(0) == 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.mu = 1  # type: ignore[misc]
    with pytest.raises(ConfigError, match="crop_range"):
        config.stored_length(5)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("mu", 0),
        ("mu", True),
        ("mu", 2.5),
        ("tau", 1.5),
        ("tau", "high"),
        ("lambda_u", -1.0),
        ("lambda_u", math.inf),
        ("window", -1),
        ("crop_range", 11),  # longer than 2 * window: l + c would not fit in l + 2w
        ("inv_label_ratio", 0),
        ("labelled_batch", 0),
        ("unlabelled_capacity", 0),
        ("reward_update", 0),
    ],
)
def test_surf_config_bad_values_name_their_field(field: str, value: object) -> None:
    with pytest.raises(ConfigError, match=rf"surf\.{field}"):
        SURFConfig(**{field: value})  # type: ignore[arg-type]
