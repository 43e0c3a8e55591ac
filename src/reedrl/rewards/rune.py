"""RUNE (Liang et al. 2022): the reward ensemble's disagreement as an exploration bonus.

The agent trains on ``r_mean + beta_t * r_std``, where ``r_mean`` and ``r_std`` are the mean and
standard deviation over the ensemble members of ``r_hat(s, a)``, and
``beta_t = beta0 * (1 - decay)^t`` with ``t`` the environment step (SPEC.md, "Baselines").
Both are computed when a transition is stored and recomputed whenever the buffer is
relabelled; the weight is applied when a batch is drawn, so it decays between relabels too.

The standard deviation is the population one (``ddof=0``), as ``np.std`` over members.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reedrl.errors import ConfigError
from reedrl.rewards.ensemble import RewardEnsemble


@dataclass(frozen=True)
class RuneConfig:
    """RUNE's bonus schedule (used with ``bonus=rune``). Defaults: SPEC.md "Baselines" (RUNE's
    SAC setting)."""

    beta0: float = 0.05
    """Initial weight of the ensemble-std bonus (SPEC.md / RUNE for SAC: beta_0 = 0.05)."""
    decay: float = 1e-5
    """rho, per-environment-step decay of the weight (SPEC.md / RUNE for SAC: 1e-5)."""

    def __post_init__(self) -> None:
        if not self.beta0 >= 0:
            raise ConfigError(f"rune.beta0 must be >= 0, got {self.beta0}")
        if not 0 <= self.decay < 1:
            raise ConfigError(f"rune.decay must be in [0, 1), got {self.decay}")


class RuneBonus:
    """Scores transitions with (ensemble mean, ensemble std) and weights the std by ``beta_t``."""

    metric_prefix = "rune"
    """Its relabel metrics are ``rune/beta`` and ``rune/bonus_mean`` (sessions.csv)."""

    def __init__(self, config: RuneConfig | None = None) -> None:
        self.config = config if config is not None else RuneConfig()

    def score(self, reward_model: RewardEnsemble, obs: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(r_mean (N,), r_std (N,))`` float32 over the members of ``reward_model`` (obs as
        the model observes them: states or uint8 frames)."""
        members = reward_model.predict_members(obs, actions)  # (E, N), one forward for both
        return members.mean(axis=0, dtype=np.float32), members.std(axis=0, dtype=np.float32)

    def weight(self, step: int) -> float:
        """beta_t = beta0 * (1 - decay)^step."""
        return self.config.beta0 * (1.0 - self.config.decay) ** step
