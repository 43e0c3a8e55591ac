"""Bradley-Terry training of the reward ensemble on labelled preference pairs (B-Pref/PEBBLE)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from reedrl.errors import ConfigError
from reedrl.nn import optim
from reedrl.rewards.ensemble import RewardEnsemble, RewardModelConfig
from reedrl.rewards.losses import bradley_terry_loss, preference_accuracy_counts
from reedrl.utils.rng import require_generator

if TYPE_CHECKING:
    from reedrl.data.unlabelled import UnlabelledPool

CPU_MICRO_BATCH = 8
"""Default pairs per forward/backward on CPU (``RewardModelConfig.micro_batch_size`` = None):
4-16 pairs ran fastest per pass on the 2-core development CPU (8 most often), the full 128
about 30% slower (tests/rewards/bench_trainer.py)."""


def micro_batch_pairs(config: RewardModelConfig, device: torch.device, batch: int) -> int:
    """Pairs per forward/backward inside one step of ``batch`` pairs: ``config.micro_batch_size``,
    else :data:`CPU_MICRO_BATCH` on CPU and the whole batch on accelerators."""
    return max(1, min(config.micro_batch_size or (CPU_MICRO_BATCH if device.type == "cpu" else batch), batch))


class PreferenceRewardTrainer:
    """Trains every member on its own shuffle of the pairs with one Adam optimiser.

    Per epoch member e visits the P pairs in its own random order (SPEC.md "Reward model");
    each iteration gathers both segments of its pairs as ``(E, 2B, l, d)`` with one fancy
    index, runs one batched forward over ``(E, 2B*l, d)`` (all members in one module call) and
    takes one Adam step on the members' summed losses. Epochs repeat up to
    ``config.max_epochs`` and stop once the epoch's mean training accuracy (over members)
    exceeds ``config.stop_accuracy`` (B-Pref ``train_reward``).

    Inside a step the batch is split into micro-batches (``config.micro_batch_size``; on CPU 8
    pairs by default), each gathered and run as above, whose gradients accumulate: the same
    step up to float summation order, with activations small enough to stay in cache.
    """

    window = 0
    """Segments are stored as they are labelled: no steps on either side (``RewardTrainer.window``)."""
    pool: UnlabelledPool | None = None
    """No unlabelled pairs (``RewardTrainer.pool``)."""
    unlabelled_per_query = 0
    """No pool to add pairs to."""

    def __init__(
        self, ensemble: RewardEnsemble, config: RewardModelConfig, rng: np.random.Generator
    ) -> None:
        self.rng = require_generator(rng, "PreferenceRewardTrainer")
        self.ensemble, self.config = ensemble, config
        self.optimizer = optim.adam(
            ensemble.parameters(), lr=config.lr, betas=config.betas, weight_decay=config.weight_decay
        )

    def train(
        self,
        obs_1: np.ndarray,
        act_1: np.ndarray,
        obs_2: np.ndarray,
        act_2: np.ndarray,
        labels: np.ndarray,
        batch_size: int | None = None,
    ) -> dict[str, float]:
        """One reward update on P labelled pairs; returns ``reward/*`` metrics.

        obs_i ``(P, l, *obs_shape)`` (states, or uint8 frames ``(P, l, C, H, W)`` for a pixel
        reward model: they stay uint8 on the device and each gathered micro-batch is scaled to
        [0, 1] floats by the encoder), act_i ``(P, l, act_dim)``, labels ``(P,)`` in [0, 1]
        (1 first preferred, 0 second, 0.5 equal; no nan: skipped queries are not training data).
        ``batch_size``: pairs per Adam step. When omitted, ``config.batch_size`` (128, B-Pref);
        ``config.batch_size=None`` means "the batch is M" (paper Sec. 5) and the caller must
        then pass M here (the PEBBLE loop passes ``config.batch_size or M``).
        Metrics: ``reward/loss`` (last epoch, per-member mean BT loss), ``reward/accuracy``
        (last epoch, mean over members), ``reward/epochs``, ``reward/num_pairs``.
        """
        batch = batch_size if batch_size is not None else self.config.batch_size
        if batch is None or batch < 1:
            raise ConfigError(
                f"reward.batch_size: need a positive batch size (config or argument), got {batch!r}"
            )
        seg_obs, seg_act, targets = self._device_arrays(obs_1, act_1, obs_2, act_2, labels)
        num_pairs = targets.shape[0]
        num_members = self.ensemble.num_members
        batch = min(batch, num_pairs)
        device = self.ensemble.device
        micro = micro_batch_pairs(self.config, device, batch)

        self.ensemble.train()
        epochs, loss_value, accuracy = 0, float("nan"), float("nan")
        for _ in range(self.config.max_epochs):
            # One independent permutation of the P pairs per member (B-Pref shuffles per member).
            order = self.rng.permuted(
                np.broadcast_to(np.arange(num_pairs), (num_members, num_pairs)), axis=1
            )
            order = torch.from_numpy(order).to(device)
            loss_sum = torch.zeros((), device=device)
            correct = torch.zeros(num_members, device=device)
            decisive = torch.zeros(num_members, device=device)
            for start in range(0, num_pairs, batch):
                index = order[:, start : start + batch]  # (E, b)
                size = index.shape[1]
                self.optimizer.zero_grad(set_to_none=True)
                for sub_start in range(0, size, micro):
                    sub = index[:, sub_start : sub_start + micro]  # (E, m)
                    m = sub.shape[1]
                    # First segments at [0, P), second at [P, 2P): one gather for both.
                    segments = torch.cat([sub, sub + num_pairs], dim=1)  # (E, 2m)
                    returns = self.ensemble.segment_returns(
                        seg_obs[segments], seg_act[segments]
                    )  # (E, 2m)
                    loss, metrics = bradley_terry_loss(
                        returns[:, :m], returns[:, m:], targets[sub], self.config.label_margin
                    )
                    # Each micro-batch's per-member mean is re-weighted to its share of the batch.
                    (loss * (m / size)).backward()
                    loss_sum += metrics["loss"] * m
                    correct += metrics["correct"]
                    decisive += metrics["decisive"]
                self.optimizer.step()
            epochs += 1
            loss_value = loss_sum.item() / (num_pairs * num_members)
            accuracy = (
                float((correct / decisive).mean().item())
                if decisive.sum().item() > 0
                else float("nan")
            )
            if accuracy > self.config.stop_accuracy:
                break
        return {
            "reward/loss": loss_value,
            "reward/accuracy": accuracy,
            "reward/epochs": float(epochs),
            "reward/num_pairs": float(num_pairs),
        }

    def evaluate_accuracy(
        self,
        obs_1: np.ndarray,
        act_1: np.ndarray,
        obs_2: np.ndarray,
        act_2: np.ndarray,
        labels: np.ndarray,
    ) -> float:
        """Mean over members of the accuracy on the non-equal labels (no training; nan if none)."""
        _check_pairs(obs_1, act_1, obs_2, act_2, labels)
        returns_1 = torch.from_numpy(self.ensemble.predict_segment_returns(obs_1, act_1))
        returns_2 = torch.from_numpy(self.ensemble.predict_segment_returns(obs_2, act_2))
        correct, decisive = preference_accuracy_counts(
            returns_1, returns_2, torch.as_tensor(labels, dtype=torch.float32)
        )
        if decisive.sum().item() == 0:
            return float("nan")
        return float((correct / decisive).mean().item())

    # ------------------------------------------------------------------ checkpointing
    def state_dict(self) -> dict[str, Any]:
        """Optimiser state and the shuffling rng's state (the ensemble saves its own weights)."""
        return {"optimizer": self.optimizer.state_dict(), "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
        self.rng.bit_generator.state = state["rng"]

    # ------------------------------------------------------------------ helpers
    def _device_arrays(
        self,
        obs_1: np.ndarray,
        act_1: np.ndarray,
        obs_2: np.ndarray,
        act_2: np.ndarray,
        labels: np.ndarray,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Segments stacked as ``(2P, l, d)`` (first segments, then second) and labels ``(P,)``."""
        _check_pairs(obs_1, act_1, obs_2, act_2, labels)
        if tuple(obs_1.shape[2:]) != self.ensemble.obs_shape or act_1.shape[2] != self.ensemble.act_dim:
            raise ConfigError(
                f"obs_1/act_1: feature shapes {obs_1.shape[2:]}/{act_1.shape[2]} differ from the ensemble's "
                f"{self.ensemble.obs_shape}/{self.ensemble.act_dim}"
            )
        if np.isnan(labels).any():
            raise ConfigError(
                "labels: nan (skipped) labels are not training data; use PreferenceDataset.training_arrays()"
            )
        if ((labels < 0) | (labels > 1)).any():
            raise ConfigError("labels: must lie in [0, 1] (1 first preferred, 0 second, 0.5 equal)")
        device = self.ensemble.device
        # The only copy of the data per update: one concatenation, reused by every epoch.
        # Frames stay uint8 (a quarter of the memory); the encoder scales each gathered batch.
        obs_dtype = np.uint8 if obs_1.dtype == np.uint8 and obs_2.dtype == np.uint8 else np.float32
        seg_obs = torch.from_numpy(np.concatenate([obs_1, obs_2], dtype=obs_dtype)).to(device)
        seg_act = torch.from_numpy(np.concatenate([act_1, act_2], dtype=np.float32)).to(device)
        targets = torch.as_tensor(labels, dtype=torch.float32, device=device)
        return seg_obs, seg_act, targets


def _check_pairs(
    obs_1: np.ndarray, act_1: np.ndarray, obs_2: np.ndarray, act_2: np.ndarray, labels: np.ndarray
) -> None:
    """Shapes: obs_i ``(P, l, *obs_shape)``, act_i ``(P, l, act_dim)``, labels ``(P,)``, P >= 1."""
    for name, array in (("obs_1", obs_1), ("act_1", act_1), ("obs_2", obs_2), ("act_2", act_2)):
        if not isinstance(array, np.ndarray) or array.ndim < 3 or (name.startswith("act") and array.ndim != 3):
            raise ConfigError(
                f"{name}: expected a (P, l, d) array, got {getattr(array, 'shape', type(array).__name__)}"
            )
    if (
        obs_1.shape != obs_2.shape
        or act_1.shape != act_2.shape
        or obs_1.shape[:2] != act_1.shape[:2]
    ):
        raise ConfigError(
            f"obs/act: mismatched shapes {obs_1.shape}, {act_1.shape}, {obs_2.shape}, {act_2.shape}"
        )
    if not isinstance(labels, np.ndarray) or labels.shape != (obs_1.shape[0],):
        raise ConfigError(
            f"labels: expected shape ({obs_1.shape[0]},), got {getattr(labels, 'shape', None)}"
        )
    if obs_1.shape[0] == 0:
        raise ConfigError("labels: no labelled pairs to train on")
