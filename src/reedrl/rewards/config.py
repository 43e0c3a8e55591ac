"""Settings of the reward ensemble and its Bradley-Terry trainer (``reward.*``; SPEC.md "Reward model").

A module of its own so that every member network (:mod:`reedrl.rewards.saf` among them) and
the ensemble that builds them (:mod:`reedrl.rewards.ensemble`) read it without importing each
other.
"""

from __future__ import annotations

from dataclasses import dataclass

from reedrl.errors import ConfigError

OBSERVATIONS = ("state", "pixels")
"""What the reward model can observe (``RewardModelConfig.obs``)."""


@dataclass(frozen=True)
class RewardModelConfig:
    """Reward ensemble and Bradley-Terry trainer settings (SPEC.md "Reward model")."""

    obs: str = "state"
    """What the reward model observes: ``state`` (the env's state vector) or ``pixels``
    (50x50 frames, RGB for DMC, grayscale for MetaWorld; paper App. "Train Hyper-parameters").
    Pixels need ``network="saf"``: its state encoder becomes the listing's conv encoder. The
    policy acts on state either way."""

    network: str = "base"
    """Member architecture, a name in ``REWARD_NETWORKS``; "base" is PEBBLE's concat(s, a) MLP
    (SPEC.md "Reward model", paper Table "Architecture hyper-parameters", Base Reward);
    "saf" is REED's state-action fusion net (paper Sec. 4.1, ``reedrl.rewards.saf``)."""

    ensemble_size: int = 3
    """Members E. Paper Sec. 5 ("an ensemble of three networks", after PEBBLE/B-Pref)."""

    hidden_units: int = 256
    """Units per hidden layer. Paper architecture table, Base/SAF Reward: 256."""

    hidden_layers: int = 3
    """Hidden layers. Paper architecture table, Base/SAF Reward: 3."""

    state_embed_size: int = 20
    """SAF network ("saf") only: width of the state embedding z_s. Paper architecture table,
    SAF Reward / SPR Net, state embed size: 20 walker (the default), 17 cheetah,
    78 quadruped, 30 MetaWorld (same for state and image observations)."""

    action_embed_size: int = 10
    """SAF network ("saf") only: width of the action embedding z_a. Paper architecture table,
    action embed size: 10 walker (the default), 6 cheetah, 12 quadruped, 4 MetaWorld."""

    image_channels: int = 32
    """Pixels only: channels of the conv encoder's hidden layers (listing
    ``image_hidden_num_channels``; the paper gives no value, 32 is ml-reed's default)."""

    normalize_frames: bool = False
    """Pixels only: standardise the [0, 1] frames with the ImageNet mean/std inside the encoder.
    False for PEBBLE/REED (pixels "scaled to [0, 1]", paper App. "Train Hyper-parameters");
    the image-augmentation ablation's reward model sets it (paper table "Image Augmentation
    hyper-parameters": Normalize Images True)."""

    negative_slope: float = 0.01
    """LeakyReLU slope. Paper appendix listings: ``nn.LeakyReLU(negative_slope=1e-2)``."""

    lr: float = 3e-4
    """Adam learning rate. Paper Table "PEBBLE and PrefPPO", Learning rate PEBBLE: 3e-4."""

    betas: tuple[float, float] = (0.9, 0.999)
    """Adam betas. Paper Sec. 5 ("beta1 = 0.9, beta2 = 0.999")."""

    weight_decay: float = 0.0
    """Adam weight decay. Paper Sec. 5 ("no L2-regularization")."""

    batch_size: int | None = 128
    """Pairs per gradient step. 128 is B-Pref's ``reward_batch``; the paper (Sec. 5 and the
    PEBBLE table caption) says the batch equals M, the queries per session. ``None`` means
    "use M": the trainer then uses the ``batch_size`` its caller passes (the loop passes M)."""

    max_epochs: int = 50
    """Passes over the labelled pairs per reward update: B-Pref ``reward_update`` = 50 for DMC;
    use 10 for MetaWorld (SPEC.md "Reward model")."""

    stop_accuracy: float = 0.97
    """Stop the update once the epoch's mean training accuracy (over members) exceeds this.
    B-Pref ``train_reward`` loop (SPEC.md "Reward model")."""

    label_margin: float = 0.0
    """Label smoothing m: the BT target becomes y * (1 - 2m) + m. B-Pref's ``label_margin``
    (default 0, i.e. off); SPEC.md "optional label margin"."""

    micro_batch_size: int | None = None
    """Pairs per forward/backward inside one gradient step; their gradients accumulate, so the
    step is the same up to float summation order. Engineering only, not a method setting.
    ``None`` = automatic: 8 pairs on CPU (measured fastest on a 2-core CPU: a full 128-pair
    batch of length-50 segments makes 39 MB activations per layer, which the allocator maps
    and page-faults afresh on every call and no cache holds), the whole batch on accelerators."""

    predict_chunk_size: int = 2048
    """Transitions per forward when predicting without gradients (relabelling 1M transitions).
    Engineering only: on the 2-core development CPU 1-2k rows ran ~3x faster than 8k-64k
    (activations of E * chunk * hidden_units floats stay in cache)."""

    frame_chunk_size: int = 256
    """Frames per forward when predicting without gradients (pixels). Engineering only: the
    first conv layer's output is E * image_channels * 48 * 48 floats per frame (~0.9 MB for
    3 x 32), so 256 frames keep a forward at ~230 MB."""

    def __post_init__(self) -> None:
        if self.obs not in OBSERVATIONS:
            raise ConfigError(f"reward.obs: unknown {self.obs!r}; valid choices: {', '.join(OBSERVATIONS)}")
        if self.obs == "pixels" and self.network != "saf":
            raise ConfigError(
                f"reward.obs=pixels needs reward.network=saf (the conv encoder is the SAF network's "
                f"state encoder), got {self.network!r}"
            )
        _positive(
            self,
            "image_channels",
            "frame_chunk_size",
            "ensemble_size",
            "hidden_units",
            "hidden_layers",
            "state_embed_size",
            "action_embed_size",
            "max_epochs",
            "predict_chunk_size",
        )
        for name in ("batch_size", "micro_batch_size"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ConfigError(
                    f"reward.{name}: must be a positive integer or None, got {value!r}"
                )
        if not self.lr > 0:
            raise ConfigError(f"reward.lr: must be > 0, got {self.lr!r}")
        if len(self.betas) != 2 or not all(0.0 <= b < 1.0 for b in self.betas):
            raise ConfigError(f"reward.betas: need two values in [0, 1), got {self.betas!r}")
        if self.weight_decay < 0:
            raise ConfigError(f"reward.weight_decay: must be >= 0, got {self.weight_decay!r}")
        if not 0.0 <= self.stop_accuracy <= 1.0:
            raise ConfigError(
                f"reward.stop_accuracy: must lie in [0, 1], got {self.stop_accuracy!r}"
            )
        if not 0.0 <= self.label_margin < 0.5:
            raise ConfigError(
                f"reward.label_margin: must lie in [0, 0.5), got {self.label_margin!r}"
            )
        if self.negative_slope < 0:
            raise ConfigError(f"reward.negative_slope: must be >= 0, got {self.negative_slope!r}")


def _positive(config: RewardModelConfig, *names: str) -> None:
    for name in names:
        value = getattr(config, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ConfigError(f"reward.{name}: must be a positive integer, got {value!r}")
