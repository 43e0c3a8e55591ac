"""The RL agent (SAC, as B-Pref runs it) and PEBBLE's state-entropy intrinsic reward."""

from reedrl.agents.actor import SquashedGaussianActor
from reedrl.agents.sac import SACAgent, SACConfig, sac_update_flops
from reedrl.agents.state_entropy import StateEntropyConfig, StateEntropyReward, knn_distance

__all__ = [
    "SACAgent",
    "SACConfig",
    "SquashedGaussianActor",
    "StateEntropyConfig",
    "StateEntropyReward",
    "knn_distance",
    "sac_update_flops",
]
