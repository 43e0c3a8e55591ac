"""Settings of the REED self-supervised temporal-consistency task (paper Sec. 4, Table 5)."""

from __future__ import annotations

from dataclasses import dataclass

from reedrl.errors import ConfigError

OBJECTIVES = ("distillation", "contrastive")
OPTIMIZERS = ("sgd", "adam")
AUGMENTATIONS = ("weak", "strong")
GRADIENTS = ("analytic", "autograd")


@dataclass(frozen=True)
class REEDConfig:
    """REED trains the SPR task on every buffered (s, a, s_{t+k}) before a reward update.

    Defaults are the paper's walker row of Table 5 (state observations); the presets set the
    other tasks' rows (and the image-observation rows for ``reward.obs=pixels``). The objective
    is chosen by the run's ``aux`` (``reed-distillation``: SimSiam -cos with a prediction head;
    ``reed-contrastive``: SimCLR NT-Xent). The image-augmentation ablation
    (``aux=image-aug-*``) runs on the same schedule with these settings too (paper App. "Image
    Aug. Task Details": "the same as PEBBLE + REED"); ``augmentation`` and ``augment_online``
    are its own.
    """

    epochs: int = 20
    """Passes over the buffered transitions per REED update (paper T5: 20 walker)."""
    batch_size: int = 12
    """Transitions per SPR step (paper T5: 12 walker)."""
    optimizer: str = "sgd"
    """``sgd`` or ``adam`` (paper T5: SGD walker/cheetah, Adam elsewhere)."""
    lr: float = 1e-3
    """Learning rate (paper T5: 1e-3 walker)."""
    k: int = 1
    """Predict the latent state k steps ahead (paper T5: 1 for state observations)."""
    temperature: float = 0.005
    """NT-Xent temperature (paper T5 caption: 0.005; ml-reed configs use 0.5 DMC, 0.1 MetaWorld)."""
    comparison_units: int = 5
    """Projection size the prediction and target are compared in (paper T6: 5 walker)."""
    holdout_fraction: float = 0.2
    """Transitions held out to log the consistency loss (SPEC.md: 80/20 split)."""
    holdout_block: int = 1
    """Rows of the replay ring held out together: ring rows ``r // holdout_block`` are split,
    not single rows. 1 (default, as every run since the fixed split): each transition on its
    own, so a held-out row's neighbours in time are trained on. The episode length (1000 on
    DMC, whose fixed-length episodes start at multiples of it in a buffer of a multiple of it)
    holds out whole episodes: a score on data the task never saw any step of. SPEC.md and the
    paper say only "80/20"."""
    every_n_updates: int = 1
    """Run REED before every n-th reward update (paper Sec. H: every 5th for sweep-into)."""
    freeze_encoder: bool = False
    """Freeze the shared encoders and trunk during preference training (an option, not the paper's)."""
    max_transitions: int | None = None
    """Use at most this many (most recent) transitions per REED update (None: all, the paper)."""
    comparison_hidden: int = 256
    """Image observations only: hidden width of the BatchNorm/MLP/LayerNorm projector and
    predictor (listing ``consistency_comparison_hidden_size``; the paper gives no value, 256 is
    ml-reed's default and the trunk width)."""
    augmentation: str = "weak"
    """Image-augmentation ablation: ``weak`` or ``strong`` set of the paper's table "Data
    Augmentation hyper-parameters" (table "Image Augmentation hyper-parameters": Use Strong
    Augmentations False)."""
    augment_online: bool = False
    """Image-augmentation ablation: also augment the online view. False is the paper's listing
    (``ssl_forward``: the raw frame predicts its augmented view); True draws two independent
    augmentations of the frame (SimSiam's usual two views)."""
    gradient: str = "analytic"
    """How an SPR step computes its gradient on state observations: ``analytic``, the
    hand-written step of :mod:`reedrl.reed.spr_grad` (an epoch at the paper's batch of 12 runs
    1.6-1.7x faster; with plain SGD the update is applied in place), or ``autograd``, the reference. An
    implementation choice, not a hyper-parameter: the two agree up to float rounding. Frames
    and the image-augmentation task always use autograd."""

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise ConfigError(f"reed.optimizer: {self.optimizer!r}; valid choices: {', '.join(OPTIMIZERS)}")
        if self.gradient not in GRADIENTS:
            raise ConfigError(f"reed.gradient: {self.gradient!r}; valid choices: {', '.join(GRADIENTS)}")
        if self.augmentation not in AUGMENTATIONS:
            raise ConfigError(
                f"reed.augmentation: {self.augmentation!r}; valid choices: {', '.join(AUGMENTATIONS)}"
            )
        for name in ("epochs", "batch_size", "k", "comparison_units", "every_n_updates", "comparison_hidden", "holdout_block"):
            if getattr(self, name) < 1:
                raise ConfigError(f"reed.{name} must be >= 1, got {getattr(self, name)}")
        if not self.temperature > 0:
            raise ConfigError(f"reed.temperature must be > 0, got {self.temperature}")
        if not 0.0 <= self.holdout_fraction < 1.0:
            raise ConfigError(f"reed.holdout_fraction must lie in [0, 1), got {self.holdout_fraction}")
        if self.max_transitions is not None and self.max_transitions < 2:
            raise ConfigError(f"reed.max_transitions must be >= 2 or None, got {self.max_transitions}")
