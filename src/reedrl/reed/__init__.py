"""REED (paper Sec. 4): the SPR temporal-consistency task that shares the SAF reward
network's encoders and trunk (on states or frames), its two losses, representation-collapse
diagnostics, and the image-augmentation SSL ablation (paper App. "Image Aug. Task Details").

The schedule that trains either task inside the PEBBLE loop lives in :mod:`reedrl.reed.task`.
"""

from reedrl.reed.diagnostics import (
    collapse_metrics,
    consecutive_cosine,
    embedding_std,
    is_collapsed,
)
from reedrl.reed.image_aug import ImageAugHeads, ImageAugTask, image_aug_forward
from reedrl.reed.losses import contrastive_loss, distillation_loss
from reedrl.reed.spr import ImageSPRHeads, SPRHeads, SPRTask, spr_forward

__all__ = [
    "ImageAugHeads",
    "ImageAugTask",
    "ImageSPRHeads",
    "SPRHeads",
    "SPRTask",
    "collapse_metrics",
    "consecutive_cosine",
    "contrastive_loss",
    "distillation_loss",
    "embedding_std",
    "image_aug_forward",
    "is_collapsed",
    "spr_forward",
]
