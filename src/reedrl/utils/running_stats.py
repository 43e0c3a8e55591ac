"""Exact running mean and variance of a stream of tensors (Chan et al. 1979 parallel update).

PEBBLE normalises its state-entropy reward by the running std of every k-NN distance seen so
far. B-Pref's ``update_mean_var_count_from_moments`` writes ``mean + delta + n / N`` instead of
``mean + delta * n / N`` and starts from a fake prior (count 1e-4, var 1); SPEC.md asks for the
correct statistic, so this one equals ``numpy.mean`` / ``numpy.std`` (ddof=0) over all values seen.
"""

from __future__ import annotations

import torch


class RunningMeanStd:
    """Per-feature running mean and population variance of rows ``(n, *shape)``.

    State lives on ``device`` in float64: the stream may hold millions of values, and float32
    sums of squared deviations lose digits long before that. ``update`` does no host sync.
    """

    def __init__(self, shape: tuple[int, ...] = (), device: torch.device | str = "cpu") -> None:
        self.shape = tuple(shape)
        self.device = torch.device(device)
        self.mean = torch.zeros(self.shape, dtype=torch.float64, device=self.device)
        # Sum of squared deviations from the mean ("M2"); the variance is m2 / count.
        self.m2 = torch.zeros(self.shape, dtype=torch.float64, device=self.device)
        self.count = 0

    def update(self, values: torch.Tensor) -> None:
        """Fold in a batch ``values`` of shape ``(n, *shape)`` (n may be 0)."""
        if tuple(values.shape[1:]) != self.shape:
            raise ValueError(f"RunningMeanStd expects rows of shape {self.shape}, got {tuple(values.shape)}")
        n = values.shape[0]
        if n == 0:
            return
        values = values.detach().to(device=self.device, dtype=torch.float64)
        # Two-pass moments within the batch, then Chan's exact merge with the running moments.
        batch_var, batch_mean = torch.var_mean(values, dim=0, correction=0)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean.add_(delta, alpha=n / total)
        self.m2.add_(batch_var, alpha=float(n)).add_(delta.square_(), alpha=self.count * n / total)
        self.count = total

    @property
    def var(self) -> torch.Tensor:
        """Population variance (ddof=0) of every value seen, shape ``shape``, float64."""
        if self.count == 0:
            raise RuntimeError("RunningMeanStd.var is undefined before the first update")
        return self.m2 / self.count

    @property
    def std(self) -> torch.Tensor:
        """Population standard deviation, shape ``shape``, float64."""
        return self.var.sqrt()

    def state_dict(self) -> dict[str, torch.Tensor | int]:
        return {"mean": self.mean.clone(), "m2": self.m2.clone(), "count": self.count}

    def load_state_dict(self, state: dict[str, torch.Tensor | int]) -> None:
        mean, m2, count = state["mean"], state["m2"], state["count"]
        assert isinstance(mean, torch.Tensor) and isinstance(m2, torch.Tensor) and isinstance(count, int)
        if tuple(mean.shape) != self.shape or tuple(m2.shape) != self.shape:
            raise ValueError(f"RunningMeanStd state has shape {tuple(mean.shape)}, expected {self.shape}")
        self.mean = mean.to(device=self.device, dtype=torch.float64).clone()
        self.m2 = m2.to(device=self.device, dtype=torch.float64).clone()
        self.count = count
