"""SURF (Park et al., ICLR 2022): semi-supervised reward learning with temporal cropping.

Pure building blocks of SURF's reward update (/work/shared/BASELINES.md section 1; reference
code alinlab/SURF ``reward_model_semi_dataaug.py``):

* every stored segment holds ``S = l + 2w`` steps; the teacher labels only the centre ``l``
  steps (:func:`label_stored_pairs`);
* training sums each member's per-step rewards over a random temporal crop of the stored
  segment (:func:`temporal_crop_masks`), for labelled and unlabelled pairs alike;
* unlabelled pairs get online pseudo-labels from the same member's prediction on the
  un-augmented centre (:func:`pseudo_labels`), kept when the member is confident, and add a
  masked cross-entropy (:func:`unlabelled_loss`).

Label convention (reedrl, unlike B-Pref's class index): ``1.0`` = first segment preferred,
``0.0`` = second, ``0.5`` = equal, ``nan`` = skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import torch
from torch.nn import functional as F

from reedrl.errors import ConfigError
from reedrl.teachers.base import Teacher
from reedrl.utils.rng import require_generator

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)

SURF_ROWS = ("needed", "stored")
"""Choices of :attr:`SURFConfig.rows`."""


@dataclass(frozen=True)
class SURFConfig:
    """SURF's hyper-parameters. Defaults: BASELINES.md section 1, "Defaults for reedrl".

    Task presets override ``tau`` (0.999 for cheetah, sweep-into and window-open).
    """

    mu: int = 4
    """Unlabelled pairs per labelled pair in a minibatch (``labelled_batch * mu`` unlabelled).
    Every published SURF command uses 4 ([SURF] README walker/hammer runs, [MRN] README, the
    paper's table); the code default (``config/train_PEBBLE_semi_dataaug.yaml``) is 1."""

    tau: float = 0.99
    """Confidence threshold (``threshold_u``): a pseudo-label is kept when the member's
    ``max softmax([R1, R2]) >= tau``. 0.99 in the [SURF] README runs and the paper; 0.999 for
    cheetah, sweep-into and window-open (paper notes, OnlinePbRL scripts); code default 0.95."""

    lambda_u: float = 1.0
    """Weight of the unlabelled loss. Code default 1, not overridden in the README runs."""

    window: int = 5
    """w (``dataaug_window``): steps stored on each side of the labelled centre, so a stored
    segment has ``l + 2w`` steps. Code default 5, not overridden (DMC and MetaWorld); the paper
    stores 60 steps for l = 50."""

    crop_range: int = 5
    """c: crop lengths are drawn from ``{l - c, ..., l + c}``. Code default 5, not overridden;
    the paper's crops are [45, 55] for l = 50."""

    inv_label_ratio: int = 10
    """Unlabelled candidates added per session per labelled query (``mb_size *
    inv_label_ratio``). Code default 10, MetaWorld README 10; the DMC README uses 100."""

    labelled_batch: int = 128
    """Labelled pairs per member per iteration (``train_batch_size``, hard-coded 128 in
    ``RewardModelSemiDataAug.__init__``; not M). Set it to M for the paper's batch = M
    option ([tex] L141)."""

    unlabelled_capacity: int = 500_000
    """FIFO capacity of the unlabelled pool, never cleared across sessions (code: 5e5 in
    ``put_unlabeled_queries``)."""

    reward_update: int = 200
    """Iteration factor: ``num_iters = ceil(reward_update * N_labelled / labelled_batch)``
    (``train_PEBBLE_semi_dataaug.py::learn_reward``; no early stop). Code default 200; the
    [SURF] README uses 1000 for DMC walker and 20 for MetaWorld hammer."""

    rows: str = "needed"
    """Which stored steps the reward is computed on, engineering only: ``needed`` (default) the
    steps a loss reads, each crop with gradient and, for unlabelled pairs, the rest of the
    centre without (about 15% fewer products with [45, 55] crops of 60 steps); ``stored`` every
    stored step with gradient, as SURF's code does (the reference). The same update up to float
    summation order (tests/rewards/test_surf_trainer.py)."""

    def __post_init__(self) -> None:
        if self.rows not in SURF_ROWS:
            raise ConfigError(f"surf.rows: expected one of {', '.join(SURF_ROWS)}, got {self.rows!r}")
        positive = ("mu", "inv_label_ratio", "labelled_batch", "unlabelled_capacity", "reward_update")
        for name in positive:
            _check_int(f"surf.{name}", getattr(self, name), minimum=1)
        for name in ("window", "crop_range"):
            _check_int(f"surf.{name}", getattr(self, name), minimum=0)
        _check_real("surf.tau", self.tau)
        if not 0.0 <= self.tau <= 1.0:
            raise ConfigError(f"surf.tau must be in [0, 1], got {self.tau!r}")
        _check_real("surf.lambda_u", self.lambda_u)
        if not (self.lambda_u >= 0 and math.isfinite(self.lambda_u)):
            raise ConfigError(f"surf.lambda_u must be finite and >= 0, got {self.lambda_u!r}")
        # The longest crop, l + c, must fit in the stored l + 2w steps whatever l is.
        if self.crop_range > 2 * self.window:
            raise ConfigError(
                f"surf.crop_range ({self.crop_range}) must be <= 2 * surf.window ({2 * self.window}): "
                "a crop of l + crop_range steps must fit in the stored l + 2 * window"
            )

    def stored_length(self, segment_length: int) -> int:
        """S = l + 2w, the steps stored per segment for a labelled length ``segment_length``."""
        _check_int("segment_length", segment_length, minimum=1)
        if segment_length - self.crop_range < 1:
            raise ConfigError(
                f"surf.crop_range ({self.crop_range}) must be < the labelled segment length "
                f"(pebble.segment_length = {segment_length}): the shortest crop needs at least one step"
            )
        return segment_length + 2 * self.window

    def num_iterations(self, num_labelled: int) -> int:
        """Reward-update iterations for ``num_labelled`` labelled pairs (all sessions so far):
        ``ceil(reward_update * num_labelled / labelled_batch)``."""
        _check_int("num_labelled", num_labelled, minimum=0)
        # Integer ceiling division: exact, unlike float ceil for large counts.
        return -(-self.reward_update * int(num_labelled) // self.labelled_batch)


def temporal_crop_masks(
    n_pairs: int,
    stored_len: int,
    segment_len: int,
    crop_range: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Random temporal crops of a batch of stored pairs (SURF ``get_cropping_mask``).

    Per pair one length ``L ~ U{segment_len - crop_range, ..., segment_len + crop_range}``
    (both ends inclusive) is shared by both segments, and the starts
    ``s1, s2 ~ U{0, ..., stored_len - L}`` (inclusive) are drawn independently.
    Returns ``(mask1, mask2)``, bool ``(n_pairs, stored_len)``, True on ``[s, s + L)``.
    Draw order from ``rng``: all lengths, then all first starts, then all second starts.
    """
    rng = require_generator(rng, "temporal_crop_masks")
    _check_int("n_pairs", n_pairs, minimum=0)
    _check_int("stored_len", stored_len, minimum=1)
    _check_int("segment_len", segment_len, minimum=1)
    _check_int("crop_range", crop_range, minimum=0)
    shortest, longest = segment_len - crop_range, segment_len + crop_range
    if shortest < 1:
        raise ConfigError(
            f"crop_range ({crop_range}) must be < segment_len ({segment_len}): "
            "the shortest crop needs at least one step"
        )
    if longest > stored_len:
        raise ConfigError(
            f"stored_len ({stored_len}) must be >= segment_len + crop_range ({longest}): "
            "the longest crop must fit in the stored segment"
        )
    lengths = rng.integers(shortest, longest, size=n_pairs, endpoint=True)
    # ``high`` is per pair: each start ranges over the positions where its crop fits.
    starts_1 = rng.integers(0, stored_len - lengths, endpoint=True)
    starts_2 = rng.integers(0, stored_len - lengths, endpoint=True)
    steps = np.arange(stored_len)
    mask_1 = (steps >= starts_1[:, None]) & (steps < (starts_1 + lengths)[:, None])
    mask_2 = (steps >= starts_2[:, None]) & (steps < (starts_2 + lengths)[:, None])
    return mask_1, mask_2


def pseudo_labels(
    step_r1: ArrayT, step_r2: ArrayT, window: int, tau: float
) -> tuple[ArrayT, ArrayT]:
    """Each member's own pseudo-labels for unlabelled pairs (SURF ``semi_train_reward``).

    step_r1, step_r2: ``(E, N, S)`` per-step predicted rewards of member e on the stored
    segments (numpy or torch; torch inputs are detached, no gradient flows). Member e's
    returns are the sums over the un-augmented centre, steps ``[window, S - window)``;
    ``p = softmax([R1, R2])``. Returns ``(labels, keep)``, both ``(E, N)`` and of the input's
    kind (torch on the input's device): labels float, ``1.0`` when the member ranks the first
    segment higher, ``0.0`` the second; keep bool, ``max p >= tau``.

    Ties (``R1 == R2``): label ``1.0`` (first), like the reference's ``argmax``, which returns
    the first maximal index; such a pair has ``max p = 0.5`` and is kept only when
    ``tau <= 0.5``. NaN returns are never kept.
    """
    if isinstance(step_r1, torch.Tensor) != isinstance(step_r2, torch.Tensor):
        raise TypeError("step_r1 and step_r2 must both be numpy arrays or both torch tensors")
    if tuple(step_r1.shape) != tuple(step_r2.shape) or len(step_r1.shape) != 3:
        raise ValueError(
            f"step_r1/step_r2: expected equal (E, N, S) shapes, got {tuple(step_r1.shape)} "
            f"and {tuple(step_r2.shape)}"
        )
    stored = step_r1.shape[2]
    _check_centre(stored, window)
    _check_real("tau", tau)
    if not 0.0 <= tau <= 1.0:
        raise ConfigError(f"tau must be in [0, 1], got {tau!r}")

    if isinstance(step_r1, torch.Tensor):
        assert isinstance(step_r2, torch.Tensor)
        returns = torch.stack(
            [
                step_r1.detach()[..., window : stored - window].sum(dim=-1),
                step_r2.detach()[..., window : stored - window].sum(dim=-1),
            ],
            dim=-1,
        )  # (E, N, 2)
        return confident_labels(returns, tau)

    r1 = np.asarray(step_r1, dtype=np.float64)[..., window : stored - window].sum(axis=-1)
    r2 = np.asarray(step_r2, dtype=np.float64)[..., window : stored - window].sum(axis=-1)
    # max softmax([R1, R2]) = sigmoid(|R1 - R2|); the tanh form cannot overflow.
    confidence = 0.5 * (1.0 + np.tanh(0.5 * np.abs(r1 - r2)))
    labels_np = (r1 >= r2).astype(np.float64)
    return labels_np, confidence >= tau


def confident_labels(returns: torch.Tensor, tau: float) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`pseudo_labels` from the centre returns ``(..., 2)`` ``[R1, R2]`` (detached):
    ``(labels, keep)`` of shape ``(...)``, labels ``1.0`` where ``R1 >= R2``, keep where
    ``max softmax([R1, R2]) >= tau``."""
    with torch.no_grad():
        returns = returns.detach()
        if not returns.is_floating_point():
            returns = returns.float()
        confidence = torch.softmax(returns, dim=-1).amax(dim=-1)
        # ``>=`` makes ties go to the first segment (class 0 -> label 1.0).
        labels = (returns[..., 0] >= returns[..., 1]).to(returns.dtype)
        return labels, confidence >= tau


def unlabelled_loss(
    logits: torch.Tensor,
    labels: torch.Tensor | np.ndarray,
    keep: torch.Tensor | np.ndarray,
    lambda_u: float,
) -> torch.Tensor:
    """SURF's masked pseudo-label cross-entropy, ``lambda_u * mean_N(CE * keep)``.

    logits: ``(N, 2)`` cropped segment sums ``[R1, R2]`` (differentiable), or ``(E, N, 2)``
        with one row per member.
    labels: ``(N,)`` / ``(E, N)`` in reedrl's convention (``1.0`` -> class 0, the first
        segment; ``0.0`` -> class 1). The cross-entropy is taken against the soft target
        ``[y, 1 - y]``, which for hard labels is exactly ``CE(logits, class)``.
    keep: ``(N,)`` / ``(E, N)`` bool (a 0/1 mask is read as ``!= 0``); dropped pairs contribute 0 but stay in the
        denominator (the mean is over all N pairs, as the reference code does).
    Returns a scalar: for ``(E, N, 2)`` the sum over members of each member's mean (the
    ensemble convention of :func:`reedrl.rewards.losses.bradley_terry_loss`).
    """
    if logits.dim() not in (2, 3) or logits.shape[-1] != 2:
        raise ValueError(f"logits: expected (N, 2) or (E, N, 2), got {tuple(logits.shape)}")
    _check_real("lambda_u", lambda_u)
    if not (lambda_u >= 0 and math.isfinite(lambda_u)):
        raise ConfigError(f"lambda_u must be finite and >= 0, got {lambda_u!r}")
    labels_t = torch.as_tensor(labels, device=logits.device)
    keep_t = torch.as_tensor(keep, device=logits.device)
    batch_shape = tuple(logits.shape[:-1])
    for name, value in (("labels", labels_t), ("keep", keep_t)):
        if tuple(value.shape) != batch_shape:
            raise ValueError(f"{name}: expected shape {batch_shape}, got {tuple(value.shape)}")
    if keep_t.dtype != torch.bool:
        keep_t = keep_t != 0  # a 0/1 float or int mask means the same
    if batch_shape[-1] == 0:
        # An empty batch adds nothing; multiplying keeps the graph and the device.
        return logits.sum() * 0.0
    # Dropped pairs may carry any label (even nan); replace it so 0 * nan cannot reach the
    # gradient of the kept ones.
    one = torch.ones((), dtype=logits.dtype, device=logits.device)
    target = torch.where(keep_t, labels_t.to(logits.dtype), one)
    log_p = F.log_softmax(logits, dim=-1)
    cross_entropy = -(target * log_p[..., 0] + (1.0 - target) * log_p[..., 1])
    per_member = (cross_entropy * keep_t.to(logits.dtype)).mean(dim=-1)
    return lambda_u * per_member.sum()


def label_stored_pairs(
    teacher: Teacher, r1: np.ndarray, r2: np.ndarray, window: int
) -> np.ndarray:
    """Teacher labels of stored pairs from their centre steps only.

    r1, r2: ``(N, S)`` true per-step rewards of stored segments, ``S = l + 2 * window``.
    The teacher sees ``r[:, window : S - window]`` (the l labelled steps) for every rule
    (skip, equal, myopia, the preference itself), so it should be built with
    ``segment_length = l``. The reference code recomputes the returns over all S steps
    after its skip filter when eps_skip > 0; passing only the centre avoids that fault.
    Returns the teacher's ``(N,)`` labels (1.0 first, 0.0 second, 0.5 equal, nan skipped).
    """
    r1 = np.asarray(r1)
    r2 = np.asarray(r2)
    if r1.ndim != 2 or r1.shape != r2.shape:
        raise ValueError(f"r1/r2: expected equal (N, S) shapes, got {r1.shape} and {r2.shape}")
    stored = r1.shape[1]
    _check_centre(stored, window)
    return np.asarray(
        teacher.label(r1[:, window : stored - window], r2[:, window : stored - window])
    )


# ---------------------------------------------------------------------- validation helpers
def _check_int(name: str, value: object, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"{name} must be an int, got {value!r}")
    if value < minimum:
        raise ConfigError(f"{name} must be >= {minimum}, got {value!r}")


def _check_real(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{name} must be a number, got {value!r}")


def _check_centre(stored: int, window: int) -> None:
    """The centre ``[window, stored - window)`` must hold at least one step."""
    _check_int("window", window, minimum=0)
    if stored - 2 * window < 1:
        raise ConfigError(
            f"window ({window}) leaves no centre in a stored segment of {stored} steps "
            "(need stored_len - 2 * window >= 1)"
        )
