"""Reward stability probe (paper App. H.1): the learned reward on a fixed set of transitions.

After every reward update the probe predicts r_hat (the ensemble mean the buffer is
relabelled with) for the same transitions; the variance of each transition's prediction
across updates is the paper's reward-stability measure. The probe set is drawn once, at the
first reward update, uniformly from the buffer (the seed and unsupervised-exploration data),
and kept in the checkpoint, so a resumed run probes the same transitions.
"""

from __future__ import annotations

import numpy as np

from reedrl.algorithms.hooks import LoopHook, SessionContext

"""One row per reward update: ``step``, ``session``, ``r0000``, ``r0001``, ..."""


class RewardProbe(LoopHook):
    """Records r_hat on ``size`` fixed buffered transitions after each reward update."""

    def __init__(self, size: int, rng: np.random.Generator) -> None:
        if size <= 0:
            raise ValueError(f"probe size must be positive, got {size}")
        self.size, self.rng = size, rng
        self.obs: np.ndarray | None = None
        """The probe's observations: states, or uint8 frames for a pixel reward model."""
        self.actions: np.ndarray | None = None
        self.latest: np.ndarray | None = None
        """Predictions of the last reward update (read by the run's logger)."""

    def after_reward_update(self, context: SessionContext) -> dict[str, float]:
        if self.obs is None:
            available = len(context.buffer)
            rows = np.sort(self.rng.choice(available, size=min(self.size, available), replace=False))
            frames = context.buffer.frames
            if context.reward_model.observes_frames:  # a pixel reward scores the rows' frames
                assert frames is not None
                self.obs = frames.frames(rows).copy()
            else:
                self.obs = context.buffer.obs[rows].copy()
            self.actions = context.buffer.actions[rows].copy()
        assert self.actions is not None
        previous = self.latest
        self.latest = context.reward_model.predict(self.obs, self.actions)
        if previous is None:
            return {}
        return {"reward/probe_mean_abs_change": float(np.abs(self.latest - previous).mean())}

    def row(self, step: int, session: int) -> dict[str, float]:
        """The CSV row of the last update."""
        assert self.latest is not None
        return {"step": step, "session": session, **{f"r{i:04d}": float(v) for i, v in enumerate(self.latest)}}

    def state_dict(self) -> dict:
        return {"obs": self.obs, "actions": self.actions, "latest": self.latest, "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.obs, self.actions, self.latest = state["obs"], state["actions"], state["latest"]
        self.rng.bit_generator.state = state["rng"]

