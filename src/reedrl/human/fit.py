"""Which B-Pref teacher explains a person? Fit the synthetic teacher's scalars to human answers.

The simulator knows every labelled segment's true per-step rewards, so a person's answers
can be scored against the B-Pref teacher model (``reedrl.teachers.synthetic``; Lee et al.
2021) and the scalars that explain them best estimated, per labeller:

- ``gamma`` (myopia): the deciding returns are ``R_w = sum_t gamma^(H-1-t) r_t``;
- ``beta`` (rationality) and ``eps_mistake``, with a left/right ``position_bias`` ``b``: a
  non-equal, non-skip answer picks the segment shown on the left with probability
  ``(1 - eps) s + eps (1 - s)``, ``s = sigmoid(beta (R_w,left - R_w,right) + b)``;
  maximum likelihood over a grid (gamma, eps) and beta on a log grid up to "deterministic",
  the bias ``b`` with a N(0, 1) prior (:data:`BIAS_PRIOR`);
- ``thres_equal``: the return gap below which "equal" is answered, the threshold that best
  separates the equal answers from the others (B-Pref's rule ``|R1 - R2| < thres_equal``);
  ``eps_equal`` expresses it as B-Pref does, against the margin ``mean episode return x
  segment length / episode length`` of the run (``episodes.csv``);
- ``thres_skip`` / ``eps_skip`` likewise from the skipped answers (``max(R1, R2) < thres_skip``).

The result places a person beside the six synthetic teachers and gives the
``pebble.teacher_overrides`` that rerun a protocol with the fitted synthetic teacher.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from reedrl.human.store import LabelStore
from reedrl.runs.files import EPISODES_FILE

GAMMAS = (1.0, 0.99, 0.98, 0.95, 0.9, 0.85, 0.8, 0.7)
BETAS = tuple(float(b) for b in np.logspace(-2, 2.5, 28))
MISTAKES = tuple(float(e) for e in np.linspace(0.0, 0.45, 10))
BIASES = tuple(float(b) for b in np.linspace(-1.5, 1.5, 13))
BIAS_PRIOR = 1.0
"""Standard deviation (logits) of the Gaussian prior on the position bias: with a nearly
deterministic person any small bias explains the few near-ties, so the bias is the MAP
estimate; a real preference for one side earns far more than the prior costs."""


@dataclass(frozen=True)
class TeacherFit:
    """The fitted scalars of one labeller (or of everyone: ``labeller == "all"``)."""

    labeller: str
    answers: int
    decided: int
    """Answers that picked a side (neither equal nor skip): what beta, eps and b are fitted on."""
    beta: float
    """Inverse temperature; ``inf`` when the largest grid value fits best (deterministic)."""
    eps_mistake: float
    gamma: float
    position_bias: float
    """``b`` in logits: > 0 leans to the left clip."""
    left_share: float
    """Share of decided answers that picked the left clip (0.5: no position preference)."""
    thres_equal: float
    thres_skip: float
    eps_equal: float
    eps_skip: float
    log_likelihood: float
    """Of the decided answers at the fit (the bias prior's log density included)."""
    agreement_with_oracle: float
    """Share of decided answers the oracle (larger undiscounted return) would have given."""

    def overrides(self) -> dict[str, float]:
        """``pebble.teacher_overrides`` of the fitted synthetic teacher (B-Pref's -1 for deterministic)."""
        return {
            "beta": -1.0 if math.isinf(self.beta) else round(self.beta, 4),
            "gamma": self.gamma,
            "eps_mistake": round(self.eps_mistake, 4),
            "eps_equal": round(self.eps_equal, 4) if math.isfinite(self.eps_equal) else 0.0,
            "eps_skip": round(self.eps_skip, 4) if math.isfinite(self.eps_skip) else 0.0,
        }


def answers_with_rewards(store: LabelStore) -> list[dict[str, Any]]:
    """Every answer with the true rewards of the clips shown left and right ``(H,)``; gold
    queries' answers too (``human.gold_per_session``): never trained on, but real answers of
    the labeller to pairs whose returns are known like any other's."""
    rows = []
    cache: dict[int, dict[str, np.ndarray]] = {}
    for answer in store.answers():
        arrays = cache.setdefault(answer["query"], store.arrays(answer["query"]))
        first, second = arrays["true_rewards_1"].astype(np.float64), arrays["true_rewards_2"].astype(np.float64)
        left, right = (second, first) if answer["swapped"] else (first, second)
        rows.append({**answer, "rewards_left": left, "rewards_right": right})
    return rows


def fit_teacher(answers: list[dict[str, Any]], margin: float | None = None, labeller: str = "all") -> TeacherFit:
    """Fit the B-Pref scalars to ``answers`` (:func:`answers_with_rewards` rows). ``margin``:
    the run's ``mean episode return x segment length / episode length`` for ``eps_*``."""
    if not answers:
        raise ValueError("no answers to fit")
    choices = np.array([a["choice"] for a in answers])
    left = np.stack([a["rewards_left"] for a in answers])
    right = np.stack([a["rewards_right"] for a in answers])
    horizon = left.shape[1]
    gap = np.abs(left.sum(1) - right.sum(1))
    best_return = np.maximum(left.sum(1), right.sum(1))
    decided = (choices == "left") | (choices == "right")
    picked_left = (choices == "left")[decided].astype(np.float64)

    best = (-math.inf, 1.0, 0.0, 0.0, 1.0)
    if decided.any():
        betas = np.array(BETAS)[:, None, None]
        biases = np.array(BIASES)[None, :, None]
        for gamma in GAMMAS:
            weights = gamma ** np.arange(horizon - 1, -1, -1, dtype=np.float64)
            diff = ((left - right) @ weights)[decided][None, None, :]  # left minus right, discounted
            s = 0.5 * (1.0 + np.tanh(0.5 * (betas * diff + biases)))  # (beta, bias, answers)
            chosen = np.where(picked_left[None, None, :] == 1.0, s, 1.0 - s)  # sigmoid of the side picked
            for eps in MISTAKES:
                # P(the answer given) = (1 - eps) chosen + eps (1 - chosen)
                ll = np.log(np.maximum(eps + (1.0 - 2.0 * eps) * chosen, 1e-12)).sum(axis=2)
                score = ll - 0.5 * (np.array(BIASES)[None, :] / BIAS_PRIOR) ** 2  # MAP in the bias
                i, j = np.unravel_index(int(np.argmax(score)), score.shape)
                if score[i, j] > best[0] + 1e-9:
                    best = (float(score[i, j]), float(BETAS[i]), float(BIASES[j]), float(eps), float(gamma))
    log_likelihood, beta, bias, eps, gamma = best
    if beta >= BETAS[-1]:
        beta = math.inf
    oracle_left = (left.sum(1) > right.sum(1))[decided]
    agreement = float(np.mean(oracle_left == picked_left.astype(bool))) if decided.any() else math.nan
    thres_equal = _threshold(gap, choices == "equal")
    thres_skip = _threshold(best_return, choices == "skip")
    eps_equal = thres_equal / margin if margin and margin > 0 else math.nan
    eps_skip = thres_skip / margin if margin and margin > 0 else math.nan
    return TeacherFit(
        labeller=labeller, answers=len(answers), decided=int(decided.sum()), beta=beta, eps_mistake=eps, gamma=gamma,
        position_bias=bias, left_share=float(picked_left.mean()) if decided.any() else math.nan,
        thres_equal=thres_equal, thres_skip=thres_skip, eps_equal=eps_equal, eps_skip=eps_skip,
        log_likelihood=log_likelihood, agreement_with_oracle=agreement,
    )


MIN_FIT_ANSWERS = 20
"""Below this many answers a labeller's fit is printed with a warning: its intervals span most
of the grid."""
INTERVAL_FIELDS = ("eps_mistake", "beta", "agreement_with_oracle")
"""The fitted values :func:`bootstrap_intervals` gives 95% intervals for."""


def bootstrap_intervals(answers: list[dict[str, Any]], margin: float | None = None, resamples: int = 200,
                        seed: int = 0) -> dict[str, tuple[float, float]]:
    """95% percentile-bootstrap intervals of :data:`INTERVAL_FIELDS`: the fit repeated on
    ``resamples`` resamples of the answers (with replacement, a seeded generator), the 2.5th
    and 97.5th percentiles of each value (``beta`` may be ``inf``: deterministic)."""
    rng = np.random.default_rng(seed)
    values: dict[str, list[float]] = {name: [] for name in INTERVAL_FIELDS}
    for _ in range(resamples):
        sample = [answers[i] for i in rng.integers(0, len(answers), size=len(answers))]
        fit = fit_teacher(sample, margin)
        for name in INTERVAL_FIELDS:
            values[name].append(getattr(fit, name))
    out = {}
    for name, found in values.items():
        finite = np.asarray(found, np.float64)
        finite = finite[~np.isnan(finite)]
        if len(finite) == 0:
            out[name] = (math.nan, math.nan)
            continue
        low, high = np.percentile(finite, [2.5, 97.5], method="lower"), np.percentile(finite, [2.5, 97.5], method="higher")
        out[name] = (float(low[0]), float(high[1]))
    return out


def _threshold(values: np.ndarray, positive: np.ndarray) -> float:
    """The ``t`` for which ``values < t`` best matches ``positive`` (0 when none is positive)."""
    if not positive.any():
        return 0.0
    candidates = np.concatenate([[0.0], np.sort(values) + 1e-9])
    correct = [np.sum((values < t) == positive) for t in candidates]
    return float(candidates[int(np.argmax(correct))])


def run_margin(run_dir: Path, segment_length: int, episode_length: int) -> float | None:
    """B-Pref's margin from the run's mean training episode return (``episodes.csv``)."""
    path = Path(run_dir) / EPISODES_FILE
    if not path.is_file():
        return None
    with open(path, newline="") as f:
        returns = [float(row["return"]) for row in csv.DictReader(f)]
    return float(np.mean(returns)) * segment_length / episode_length if returns else None


def fit_run(run_dir: Path, segment_length: int, episode_length: int,
            resamples: int = 200) -> list[tuple[TeacherFit, dict[str, tuple[float, float]]]]:
    """One fit per labeller, then one over everyone, each with its :func:`bootstrap_intervals`;
    written to ``RUN/human/teacher_fit.json``."""
    store = LabelStore(Path(run_dir) / "human" / "labels.sqlite")
    rows = answers_with_rewards(store)
    if not rows:
        raise ValueError(f"{run_dir}: no human answers yet")
    margin = run_margin(run_dir, segment_length, episode_length)
    names = sorted({row["labeller"] for row in rows})
    groups = [(name, [r for r in rows if r["labeller"] == name]) for name in names]
    if len(names) > 1:
        groups.append(("all", rows))
    fits = [(fit_teacher(group, margin, name), bootstrap_intervals(group, margin, resamples)) for name, group in groups]
    out = Path(run_dir) / "human" / "teacher_fit.json"
    out.write_text(json.dumps([{**asdict(f), "overrides": f.overrides(), "intervals": intervals} for f, intervals in fits],
                              indent=2, default=str))
    return fits
