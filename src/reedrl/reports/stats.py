"""Aggregate statistics of the report in the manner of rliable (Agarwal et al., NeurIPS 2021).

Per condition and method, from the per-run normalised returns (paper Eq. 6):

* the interquartile mean (IQM, the 25% trimmed mean) and the mean, each with a 95% stratified
  bootstrap confidence interval (percentile method);
* the performance profile: the fraction of runs whose score is above tau, with a 95% band;
* the probability of improvement P(X > Y) of a method X over a baseline Y (the Mann-Whitney
  U statistic over all run pairs, ties counting one half) with its 95% interval, from X's and
  Y's runs resampled independently.

Scores are ``(runs,)`` or, as rliable's, ``(runs, tasks)`` arrays; the bootstrap resamples the
runs within each task (the strata). The point estimates are rliable's own functions
(:mod:`rliable.metrics`). The replicates are computed here, vectorised, from an explicit seeded
:class:`numpy.random.Generator`: rliable 1.2.0's ``StratifiedBootstrap`` draws its indices from
the global ``np.random`` and ignores its ``random_state`` argument, so two calls with the same
seed give different intervals (and a report would not regenerate byte for byte).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from reedrl.errors import ConfigError

BOOTSTRAP_SEED = 20211206
"""Root seed of every bootstrap (the key of each estimate is mixed in, see :func:`bootstrap_rng`)."""
BOOTSTRAP_REPS = 10_000
"""Replicates of the interval estimates (rliable's default is 50,000; 10,000 keeps the
Monte-Carlo error of a 95% bound of a few-seed estimate well under the rounding of the tables)."""
PROFILE_REPS = 2_000
"""Replicates of the performance-profile bands (rliable's default)."""
CONFIDENCE = 0.95
IQM_TRIM = 0.25  # rliable.metrics.aggregate_iqm: scipy's trim_mean with proportiontocut=0.25


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap confidence interval; NaN bounds: no interval (one run)."""

    estimate: float
    low: float
    high: float

    @property
    def has_interval(self) -> bool:
        return not (math.isnan(self.low) or math.isnan(self.high))


@dataclass(frozen=True)
class Profile:
    """A performance profile: at each ``taus[i]``, the fraction of runs scoring above it."""

    taus: np.ndarray
    fraction: np.ndarray
    low: np.ndarray
    high: np.ndarray


def _as_matrix(scores: np.ndarray | Sequence[float]) -> np.ndarray:
    matrix = np.asarray(scores, dtype=np.float64)
    if matrix.ndim == 1:
        matrix = matrix[:, None]
    if matrix.ndim != 2 or matrix.shape[0] < 1 or matrix.shape[1] < 1:
        raise ConfigError(f"scores must be a non-empty (runs,) or (runs, tasks) array, got shape {matrix.shape}")
    if not np.all(np.isfinite(matrix)):
        raise ConfigError("scores must be finite")
    return matrix


def bootstrap_rng(*key: object) -> np.random.Generator:
    """The Generator of one estimate: :data:`BOOTSTRAP_SEED` and a hash of ``key`` (e.g. the
    condition and method), so an estimate's interval does not depend on which others the
    report computes, nor on their order."""
    digest = hashlib.sha256(repr(key).encode()).digest()
    return np.random.default_rng([BOOTSTRAP_SEED, *np.frombuffer(digest[:16], dtype=np.uint32).tolist()])


def stratified_resample(scores: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """``reps`` stratified bootstrap samples of ``scores`` ``(runs, tasks)``: runs drawn with
    replacement within each task, as rliable's ``StratifiedBootstrap``. Returns ``(reps, runs, tasks)``."""
    runs, tasks = scores.shape
    index = rng.integers(0, runs, size=(reps, runs, tasks))
    return scores[index, np.arange(tasks)]


def stratified_counts(runs: int, tasks: int, reps: int, rng: np.random.Generator) -> np.ndarray:
    """The same resampling as counts: how often each run is drawn in each of ``reps``
    stratified resamples, ``(reps, runs, tasks)`` (each (rep, task) sums to ``runs``). A
    statistic linear in the resample's indicator values (a profile, P(X > Y)) is then a
    product with these counts instead of a pass over every drawn copy."""
    index = rng.integers(0, runs, size=(reps, runs, tasks))
    cell = (np.arange(reps)[:, None] * tasks + np.arange(tasks)[None, :]) * runs  # (reps, tasks)
    counts = np.bincount((index + cell[:, None, :]).ravel(), minlength=reps * tasks * runs)
    return counts.reshape(reps, tasks, runs).transpose(0, 2, 1)


def wilson_interval(successes: int, trials: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``successes / trials`` (Wilson 1927).

    Unlike the normal ("Wald") interval it stays inside [0, 1] and keeps close to its nominal
    coverage for the few dozen trials of a labeller's gold queries, also at 0 or ``trials``
    successes (where the Wald interval collapses to a point). Raises :class:`ConfigError` for
    ``trials < 1`` or ``successes`` outside ``[0, trials]``.
    """
    if isinstance(trials, bool) or int(trials) != trials or trials < 1:
        raise ConfigError(f"wilson_interval: trials must be a positive integer, got {trials!r}")
    if isinstance(successes, bool) or int(successes) != successes or not 0 <= successes <= trials:
        raise ConfigError(f"wilson_interval: successes must be an integer in [0, {trials}], got {successes!r}")
    if not 0.0 < confidence < 1.0:
        raise ConfigError(f"wilson_interval: confidence must be in (0, 1), got {confidence!r}")
    from statistics import NormalDist

    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    n, p = float(trials), successes / float(trials)
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    # At p = 0 (or 1) the bound is 0 (or 1) in exact arithmetic: set it, not its rounding error.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def _percentile_interval(replicates: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    alpha = 100.0 * (1.0 - confidence) / 2.0  # arch's "percentile" method, which rliable uses
    low, high = np.percentile(replicates, [alpha, 100.0 - alpha], axis=0)
    return low, high


def _iqm_of_samples(samples: np.ndarray) -> np.ndarray:
    from scipy.stats import trim_mean

    return trim_mean(samples.reshape(samples.shape[0], -1), IQM_TRIM, axis=1)


def _mean_of_samples(samples: np.ndarray) -> np.ndarray:
    return samples.mean(axis=1).mean(axis=1)  # rliable.metrics.aggregate_mean: mean of task means


def iqm(scores: np.ndarray | Sequence[float]) -> float:
    """Interquartile mean of ``scores`` over all runs and tasks (rliable's ``aggregate_iqm``:
    the mean of the middle 50% after trimming 25% at each end)."""
    from rliable import metrics

    return float(metrics.aggregate_iqm(_as_matrix(scores)))


def aggregate_mean(scores: np.ndarray | Sequence[float]) -> float:
    """Mean over tasks of the mean over runs (rliable's ``aggregate_mean``)."""
    from rliable import metrics

    return float(metrics.aggregate_mean(_as_matrix(scores)))


def interval_estimates(
    scores: np.ndarray | Sequence[float], key: tuple, reps: int = BOOTSTRAP_REPS, confidence: float = CONFIDENCE
) -> dict[str, Interval]:
    """IQM and mean of ``scores`` with stratified bootstrap percentile intervals.

    Both come from the same resamples, drawn from :func:`bootstrap_rng` of ``key``. With a single
    run there is nothing to resample: the estimates have no interval (NaN bounds).
    """
    matrix = _as_matrix(scores)
    estimates = {"IQM": iqm(matrix), "Mean": aggregate_mean(matrix)}
    if matrix.shape[0] < 2:
        return {name: Interval(value, math.nan, math.nan) for name, value in estimates.items()}
    samples = stratified_resample(matrix, reps, bootstrap_rng(*key))
    out = {}
    for name, replicates in (("IQM", _iqm_of_samples(samples)), ("Mean", _mean_of_samples(samples))):
        low, high = _percentile_interval(replicates, confidence)
        out[name] = Interval(estimates[name], float(low), float(high))
    return out


def _improvement_of_counts(x: np.ndarray, y: np.ndarray, counts_x: np.ndarray, counts_y: np.ndarray) -> np.ndarray:
    """P(X > Y) per replicate of scores ``x (nx, tasks)`` and ``y (ny, tasks)`` resampled as
    ``counts_x (reps, nx, tasks)`` and ``counts_y (reps, ny, tasks)``: the fraction of
    (x run, y run) pairs with x ahead, a tie counting 1/2, averaged over tasks."""
    per_task = []
    for task in range(x.shape[1]):
        wins = (x[:, None, task] > y[None, :, task]) + 0.5 * (x[:, None, task] == y[None, :, task])
        pairs = ((counts_x[:, :, task] @ wins) * counts_y[:, :, task]).sum(axis=1)  # sum_ij cx_i wins_ij cy_j
        per_task.append(pairs / (x.shape[0] * y.shape[0]))
    return np.mean(per_task, axis=0)


def probability_of_improvement(
    scores_x: np.ndarray | Sequence[float],
    scores_y: np.ndarray | Sequence[float],
    key: tuple,
    reps: int = BOOTSTRAP_REPS,
    confidence: float = CONFIDENCE,
) -> Interval:
    """P(X > Y): the probability that a run of X scores above a run of Y on the same task
    (rliable's ``probability_of_improvement``, averaged over tasks), with a percentile interval
    from X's and Y's runs resampled independently within each task (rliable's
    ``StratifiedIndependentBootstrap``). 0.5: the methods cannot be told apart by rank.

    Needs at least two runs of each: with one, a single comparison gives 0, 1/2 or 1.
    """
    x, y = _as_matrix(scores_x), _as_matrix(scores_y)
    if x.shape[1] != y.shape[1]:
        raise ConfigError(f"probability_of_improvement: X has {x.shape[1]} tasks and Y {y.shape[1]}")
    if x.shape[0] < 2 or y.shape[0] < 2:
        raise ConfigError("probability_of_improvement needs at least two runs of each method")
    from rliable import metrics

    estimate = float(metrics.probability_of_improvement(x, y))
    rng = bootstrap_rng(*key)
    counts_x, counts_y = stratified_counts(*x.shape, reps, rng), stratified_counts(*y.shape, reps, rng)
    replicates = _improvement_of_counts(x, y, counts_x, counts_y)
    low, high = _percentile_interval(replicates, confidence)
    return Interval(estimate, float(low), float(high))


def score_fraction_above(scores: np.ndarray | Sequence[float], taus: np.ndarray) -> np.ndarray:
    """At each tau, the fraction of all runs and tasks scoring strictly above it (rliable's
    score distribution, ``run_score_deviation``)."""
    matrix = _as_matrix(scores)
    return (matrix.reshape(-1)[None, :] > np.asarray(taus, dtype=np.float64)[:, None]).mean(axis=1)


def performance_profile(
    scores: np.ndarray | Sequence[float], taus: np.ndarray, key: tuple, reps: int = PROFILE_REPS,
    confidence: float = CONFIDENCE,
) -> Profile:
    """The performance profile of ``scores`` at ``taus`` with a stratified bootstrap percentile
    band (no band with a single run: NaN)."""
    matrix = _as_matrix(scores)
    taus = np.asarray(taus, dtype=np.float64)
    fraction = score_fraction_above(matrix, taus)
    if matrix.shape[0] < 2:
        nan = np.full(taus.shape, math.nan)
        return Profile(taus, fraction, nan, nan.copy())
    counts = stratified_counts(*matrix.shape, reps, bootstrap_rng(*key))
    above = matrix[:, :, None] > taus[None, None, :]  # (runs, tasks, taus)
    replicates = np.einsum("rnm,nmt->rt", counts, above) / matrix.size
    low, high = _percentile_interval(replicates, confidence)
    return Profile(taus, fraction, low, high)


def profile_taus(scores: Sequence[np.ndarray], points: int = 101) -> np.ndarray:
    """A tau grid for the profiles of one condition: ``points`` evenly spaced from
    min(0, lowest score) to the highest score (every method's runs), so each profile falls to 0."""
    values = np.concatenate([np.asarray(s, dtype=np.float64).reshape(-1) for s in scores])
    low, high = min(0.0, float(values.min())), float(values.max())
    if high <= low:
        high = low + 1.0
    return np.linspace(low, high, points)
