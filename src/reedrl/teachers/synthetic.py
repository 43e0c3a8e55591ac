"""B-Pref synthetic teachers: labels computed from ground-truth rewards (SPEC.md "Synthetic teachers").

A teacher has five scalars (B-Pref, Lee et al. 2021): ``beta`` (rationality), ``gamma``
(myopia), ``eps_mistake``, ``eps_skip`` and ``eps_equal``. For a query with segment rewards
``r1, r2`` of shape ``(H,)``:

1. skip: if ``thres_skip > 0`` and ``max(R1, R2) < thres_skip`` the label is ``nan``
   (``R`` = unweighted return ``sum_t r_t``).
2. equal: if ``|R1 - R2| < thres_equal`` the label is ``0.5`` (unweighted returns).
3. myopic: the deciding returns are ``R_w = sum_t gamma^(H-1-t) r_t`` (the last step counts
   fully). Exact ties ``R1_w == R2_w`` are labelled ``0.5`` by every teacher (the paper's
   appendix "Labelling Strategies": oracle and noisy "equally prefer" identical returns).
4. noisy (``beta > 0``): ``P(first preferred) = sigmoid(beta * (R1_w - R2_w))``, label
   sampled. ``beta = -1`` or ``inf``: deterministic, the larger ``R_w`` wins.
5. mistake: each label that is neither equal nor skipped is flipped with probability
   ``eps_mistake``.

Thresholds adapt through :meth:`SyntheticTeacher.update_reference`:
``margin = mean_episode_return * segment_length / episode_length``,
``thres_skip = margin * eps_skip``, ``thres_equal = margin * eps_equal``. **Before the first
call both thresholds are 0**, so nothing is skipped and only exact ties are equal; the loop
calls it before every feedback session. A non-positive threshold (e.g. from a negative mean
return) disables its rule, as in B-Pref.

The paper's appendix describes "skip" as discarding a random 10% of queries; B-Pref (which
the paper says it uses, and SPEC.md follows) implements it with the threshold above.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from reedrl.errors import ConfigError, lookup
from reedrl.utils.rng import numpy_generator


@dataclass(frozen=True)
class TeacherConfig:
    """The five B-Pref teacher scalars. Defaults are the oracle (SPEC.md "Presets")."""

    beta: float = -1.0
    """Rationality. ``> 0``: Bradley-Terry sampling with this inverse temperature; ``-1`` or
    ``inf``: deterministic (B-Pref ``teacher_beta=-1``, SPEC.md "Synthetic teachers" 4)."""

    gamma: float = 1.0
    """Myopia discount in (0, 1]; step t of H weighs ``gamma^(H-1-t)`` (SPEC.md item 3)."""

    eps_mistake: float = 0.0
    """Probability of flipping a non-equal label (SPEC.md item 5; mistake preset: 0.1)."""

    eps_skip: float = 0.0
    """Skip threshold as a fraction of the margin (SPEC.md item 1; skip preset: 0.1)."""

    eps_equal: float = 0.0
    """Equal threshold as a fraction of the margin (SPEC.md item 2; equal preset: 0.1)."""

    bpref_double_eps: bool = False
    """B-Pref compatibility: from the second :meth:`~SyntheticTeacher.update_reference` on,
    thresholds are ``margin * eps**2`` (B-Pref's PEBBLE script multiplies by eps in the script
    and again in the setter; SPEC.md calls it a bug, so the default multiplies once)."""

    def __post_init__(self) -> None:
        for field in ("beta", "gamma", "eps_mistake", "eps_skip", "eps_equal"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(
                value, (int, float, np.floating, np.integer)
            ):
                raise ConfigError(f"teacher {field} must be a number, got {value!r}")
        if not (self.beta == -1 or self.beta > 0):  # also rejects nan
            raise ConfigError(
                f"teacher beta must be > 0, inf, or -1 (deterministic), got {self.beta!r}"
            )
        if not (0 < self.gamma <= 1):
            raise ConfigError(f"teacher gamma must be in (0, 1], got {self.gamma!r}")
        for field in ("eps_mistake", "eps_skip", "eps_equal"):
            value = getattr(self, field)
            if not (0 <= value <= 1):
                raise ConfigError(f"teacher {field} must be in [0, 1], got {value!r}")
        if not isinstance(self.bpref_double_eps, bool):
            raise ConfigError(
                f"teacher bpref_double_eps must be a bool, got {self.bpref_double_eps!r}"
            )

    @property
    def deterministic(self) -> bool:
        """True when the larger weighted return always wins (no Bradley-Terry sampling)."""
        return self.beta == -1 or math.isinf(self.beta)


# SPEC.md "Presets": each preset is the oracle with one scalar changed.
TEACHER_PRESETS: dict[str, TeacherConfig] = {
    "oracle": TeacherConfig(),
    "mistake": TeacherConfig(eps_mistake=0.1),
    "noisy": TeacherConfig(beta=1.0),
    "skip": TeacherConfig(eps_skip=0.1),
    "myopic": TeacherConfig(gamma=0.9),
    "equal": TeacherConfig(eps_equal=0.1),
}


def _sigmoid(x: np.ndarray) -> np.ndarray:
    # tanh form: no overflow warnings for large |x|, unlike 1 / (1 + exp(-x)).
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class SyntheticTeacher:
    """Labels queries from ground-truth rewards following a :class:`TeacherConfig`.

    Owns its random stream (built from ``seed``), which :meth:`state_dict` captures so that
    a resumed run continues with exactly the labels it would have produced.
    """

    costly: bool = False  # labels cost nothing: the loop may recompute them on resume
    asks_person: bool = False  # labels come from the segments' ground-truth rewards

    def __init__(
        self,
        config: TeacherConfig,
        *,
        segment_length: int,
        episode_length: int,
        seed: int,
        name: str = "custom",
    ) -> None:
        for field, value in (
            ("segment_length", segment_length),
            ("episode_length", episode_length),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise ConfigError(f"teacher {field} must be a positive int, got {value!r}")
        if segment_length > episode_length:
            raise ConfigError(
                f"teacher segment_length ({segment_length}) must not exceed episode_length ({episode_length})"
            )
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"teacher seed must be a non-negative int, got {seed!r}")
        self.name = name
        self.config = config
        self.segment_length = int(segment_length)
        self.episode_length = int(episode_length)
        self._rng = numpy_generator(int(seed), "teacher")
        self._thres_skip = 0.0
        self._thres_equal = 0.0
        self._num_updates = 0  # needed by the B-Pref double-eps switch, kept in state_dict

    @property
    def thres_skip(self) -> float:
        """Return below which both segments must fall for the query to be skipped (0 = off)."""
        return self._thres_skip

    @property
    def thres_equal(self) -> float:
        """Return difference below which the label is "equal" (0 = only exact ties)."""
        return self._thres_equal

    def update_reference(self, mean_episode_return: float) -> None:
        """Set the thresholds from the mean ground-truth return of the last <= 10 episodes."""
        if not math.isfinite(float(mean_episode_return)):
            raise ConfigError(f"mean_episode_return must be finite, got {mean_episode_return!r}")
        margin = float(mean_episode_return) * self.segment_length / self.episode_length
        eps_skip, eps_equal = self.config.eps_skip, self.config.eps_equal
        if self.config.bpref_double_eps and self._num_updates >= 1:
            eps_skip, eps_equal = eps_skip**2, eps_equal**2
        self._thres_skip = margin * eps_skip
        self._thres_equal = margin * eps_equal
        self._num_updates += 1

    def label(self, rewards_1: np.ndarray, rewards_2: np.ndarray) -> np.ndarray:
        """Label ``N`` queries.

        rewards_1, rewards_2: ``(N, H)`` ground-truth per-step rewards of each segment.
        Returns ``(N,)`` float64: 1.0 first preferred, 0.0 second, 0.5 equal, nan skipped.
        """
        r1 = np.asarray(rewards_1, dtype=np.float64)
        r2 = np.asarray(rewards_2, dtype=np.float64)
        if r1.ndim != 2 or r1.shape != r2.shape or r1.shape[1] == 0:
            raise ValueError(
                f"teacher rewards must both be (N, H) with H > 0, got {r1.shape} and {r2.shape}"
            )
        if not (np.isfinite(r1).all() and np.isfinite(r2).all()):
            raise ValueError("teacher rewards must be finite")
        num_queries, horizon = r1.shape
        cfg = self.config

        returns_1, returns_2 = r1.sum(axis=1), r2.sum(axis=1)
        if cfg.gamma == 1:
            weighted_1, weighted_2 = returns_1, returns_2  # same numbers, so ties agree exactly
        else:
            weights = cfg.gamma ** np.arange(horizon - 1, -1, -1, dtype=np.float64)  # last step: 1
            weighted_1, weighted_2 = r1 @ weights, r2 @ weights

        if cfg.deterministic:
            labels = (weighted_1 > weighted_2).astype(np.float64)
        else:
            p_first = _sigmoid(cfg.beta * (weighted_1 - weighted_2))
            labels = (self._rng.random(num_queries) < p_first).astype(np.float64)
        if cfg.eps_mistake > 0:
            flip = self._rng.random(num_queries) < cfg.eps_mistake
            labels = np.where(flip, 1.0 - labels, labels)
        # Overrides, in increasing priority: equal beats mistake (SPEC.md item 5), skip beats all.
        equal = (weighted_1 == weighted_2) | (np.abs(returns_1 - returns_2) < self._thres_equal)
        labels[equal] = 0.5
        if self._thres_skip > 0:
            labels[np.maximum(returns_1, returns_2) < self._thres_skip] = np.nan
        return labels

    def state_dict(self) -> dict[str, Any]:
        """JSON-serialisable: the generator's ``bit_generator.state`` and the thresholds."""
        return {
            "rng": self._rng.bit_generator.state,
            "thres_skip": self._thres_skip,
            "thres_equal": self._thres_equal,
            "num_updates": self._num_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output (also after a JSON round trip)."""
        missing = {"rng", "thres_skip", "thres_equal", "num_updates"} - set(state)
        if missing:
            raise ConfigError(f"teacher state is missing {sorted(missing)}")
        expected = type(self._rng.bit_generator).__name__
        if state["rng"].get("bit_generator") != expected:
            raise ConfigError(
                f"teacher state rng is {state['rng'].get('bit_generator')!r}, expected {expected!r}"
            )
        self._rng.bit_generator.state = state["rng"]
        self._thres_skip = float(state["thres_skip"])
        self._thres_equal = float(state["thres_equal"])
        self._num_updates = int(state["num_updates"])

    def __repr__(self) -> str:
        return f"SyntheticTeacher(name={self.name!r}, config={self.config})"


_FIELDS = tuple(f.name for f in dataclasses.fields(TeacherConfig))


def make_teacher(
    name: str,
    *,
    segment_length: int,
    episode_length: int,
    seed: int,
    **overrides: float | bool,
) -> SyntheticTeacher:
    """Build a preset teacher (``TEACHER_PRESETS``), optionally overriding its scalars.

    ``make_teacher("oracle", segment_length=50, episode_length=1000, seed=0, eps_mistake=0.2)``.
    """
    preset = lookup(TEACHER_PRESETS, "teacher", name)
    unknown = sorted(set(overrides) - set(_FIELDS))
    if unknown:
        raise ConfigError(
            f"unknown teacher option(s) {', '.join(unknown)}; valid options: {', '.join(_FIELDS)}"
        )
    config = dataclasses.replace(preset, **overrides)
    return SyntheticTeacher(
        config, segment_length=segment_length, episode_length=episode_length, seed=seed, name=name
    )
