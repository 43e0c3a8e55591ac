"""The RL agents (SAC as B-Pref runs it; PPO for PrefPPO) and PEBBLE's state-entropy intrinsic reward."""

from reedrl.agents.actor import SquashedGaussianActor
from reedrl.agents.ppo import PPOAgent, PPOConfig, PPORollout, PPOStep, clipped_surrogate, gae
from reedrl.agents.sac import SACAgent, SACConfig, sac_update_flops
from reedrl.agents.state_entropy import StateEntropyConfig, StateEntropyReward, knn_distance

__all__ = [
    "PPOAgent",
    "PPOConfig",
    "PPORollout",
    "PPOStep",
    "SACAgent",
    "SACConfig",
    "SquashedGaussianActor",
    "StateEntropyConfig",
    "StateEntropyReward",
    "clipped_surrogate",
    "gae",
    "knn_distance",
    "sac_update_flops",
]
