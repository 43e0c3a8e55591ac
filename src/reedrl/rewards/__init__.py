"""Learned rewards: the member-network registry, the ensemble, the BT loss and its trainer."""

from reedrl.rewards.ensemble import (
    REWARD_NETWORKS,
    BaseRewardNetwork,
    RewardEnsemble,
    RewardModelConfig,
    RewardNetwork,
    make_reward_network,
    reset_ensemble_linear_,
)
from reedrl.rewards.losses import bradley_terry_loss, preference_accuracy_counts
from reedrl.rewards.trainer import PreferenceRewardTrainer

__all__ = [
    "REWARD_NETWORKS",
    "BaseRewardNetwork",
    "PreferenceRewardTrainer",
    "RewardEnsemble",
    "RewardModelConfig",
    "RewardNetwork",
    "bradley_terry_loss",
    "make_reward_network",
    "preference_accuracy_counts",
    "reset_ensemble_linear_",
]
