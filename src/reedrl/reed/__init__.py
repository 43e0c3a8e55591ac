"""REED (paper Sec. 4): the SPR temporal-consistency task that shares the SAF reward
network's encoders and trunk, its two losses, and representation-collapse diagnostics.

The schedule that trains it inside the PEBBLE loop lives in :mod:`reedrl.reed.task`.
"""

from reedrl.reed.diagnostics import (
    collapse_metrics,
    consecutive_cosine,
    embedding_std,
    is_collapsed,
)
from reedrl.reed.losses import contrastive_loss, distillation_loss
from reedrl.reed.spr import SPRHeads, spr_forward

__all__ = [
    "SPRHeads",
    "collapse_metrics",
    "consecutive_cosine",
    "contrastive_loss",
    "distillation_loss",
    "embedding_std",
    "is_collapsed",
    "spr_forward",
]
