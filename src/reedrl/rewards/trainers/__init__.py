"""Reward trainers by name (``reward_trainer`` in the run config, ``--reward-trainer``).

Trainers are declared in the method registry (``reedrl.registry``, kind ``reward_trainer``;
reedrl's in :mod:`reedrl.registry.builtin`). Every trainer follows
:class:`reedrl.algorithms.hooks.RewardTrainer` (``train``, ``state_dict``, ``load_state_dict``):

- ``bt``: PEBBLE/B-Pref's Bradley-Terry trainer (:mod:`reedrl.rewards.trainer`);
- ``surf``: SURF's semi-supervised, temporally cropped update (:mod:`reedrl.rewards.trainers.surf`);
  its stored segments have ``l + 2 surf.window`` steps and the feedback session fills its
  unlabelled pool;
- ``mrn``: MRN keeps PEBBLE's Bradley-Terry training; what it adds is the bilevel step in the
  PEBBLE loop (:class:`reedrl.algorithms.mrn.BilevelUpdate`), which steps this trainer's optimiser.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from reedrl import registry
from reedrl.rewards.ensemble import RewardEnsemble, RewardModelConfig
from reedrl.rewards.surf import SURFConfig
from reedrl.rewards.trainer import PreferenceRewardTrainer
from reedrl.rewards.trainers.surf import SURFRewardTrainer

if TYPE_CHECKING:
    from reedrl.algorithms.hooks import RewardTrainer

def make_reward_trainer(
    name: str,
    ensemble: RewardEnsemble,
    config: RewardModelConfig,
    rng: np.random.Generator,
    surf: SURFConfig | None = None,
    segment_length: int = 50,
    recent_episodes: int = 100,
) -> RewardTrainer:
    """The registered trainer ``name`` (``reedrl.registry``, kind ``reward_trainer``) over
    ``ensemble``; ``surf``, ``segment_length`` (l) and ``recent_episodes`` are SURF's."""
    build = registry.get("reward_trainer", name).build
    assert build is not None
    return build(ensemble, config, rng, surf=surf, segment_length=segment_length, recent_episodes=recent_episodes)


def build_bradley_terry(
    ensemble: RewardEnsemble, config: RewardModelConfig, rng: np.random.Generator, **_: object
) -> PreferenceRewardTrainer:
    """``bt`` and ``mrn``: PEBBLE's Bradley-Terry trainer (MRN's bilevel step is the loop's)."""
    return PreferenceRewardTrainer(ensemble, config, rng=rng)


def build_surf(
    ensemble: RewardEnsemble,
    config: RewardModelConfig,
    rng: np.random.Generator,
    surf: SURFConfig | None = None,
    segment_length: int = 50,
    recent_episodes: int = 100,
) -> SURFRewardTrainer:
    """``surf``: SURF's semi-supervised trainer."""
    return SURFRewardTrainer(ensemble, config, surf or SURFConfig(), segment_length, rng, recent_episodes)


__all__ = ["SURFRewardTrainer", "build_bradley_terry", "build_surf", "make_reward_trainer"]
