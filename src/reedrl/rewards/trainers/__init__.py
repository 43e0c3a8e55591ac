"""Reward trainers by name (``reward_trainer`` in the run config, ``--reward-trainer``).

Every trainer follows :class:`reedrl.algorithms.hooks.RewardTrainer` (``train``,
``state_dict``, ``load_state_dict``):

- ``bt``: PEBBLE/B-Pref's Bradley-Terry trainer (:mod:`reedrl.rewards.trainer`);
- ``surf``: SURF's semi-supervised, temporally cropped update (:mod:`reedrl.rewards.trainers.surf`);
  its stored segments have ``l + 2 surf.window`` steps and the feedback session fills its
  unlabelled pool;
- ``mrn``: MRN keeps PEBBLE's Bradley-Terry training; what it adds is the bilevel step in the
  PEBBLE loop (:class:`reedrl.algorithms.mrn.BilevelUpdate`), which steps this trainer's optimiser.
"""

from __future__ import annotations

import numpy as np

from reedrl.errors import UnknownNameError
from reedrl.rewards.ensemble import RewardEnsemble, RewardModelConfig
from reedrl.rewards.surf import SURFConfig
from reedrl.rewards.trainer import PreferenceRewardTrainer
from reedrl.rewards.trainers.surf import SURFRewardTrainer

REWARD_TRAINERS = ("bt", "surf", "mrn")


def make_reward_trainer(
    name: str,
    ensemble: RewardEnsemble,
    config: RewardModelConfig,
    rng: np.random.Generator,
    surf: SURFConfig | None = None,
    segment_length: int = 50,
    recent_episodes: int = 100,
) -> PreferenceRewardTrainer | SURFRewardTrainer:
    """The trainer ``name`` over ``ensemble``; ``surf``, ``segment_length`` (l) and
    ``recent_episodes`` are SURF's."""
    if name in ("bt", "mrn"):
        return PreferenceRewardTrainer(ensemble, config, rng=rng)
    if name == "surf":
        return SURFRewardTrainer(ensemble, config, surf or SURFConfig(), segment_length, rng, recent_episodes)
    raise UnknownNameError("reward trainer", name, REWARD_TRAINERS)


__all__ = ["REWARD_TRAINERS", "SURFRewardTrainer", "make_reward_trainer"]
