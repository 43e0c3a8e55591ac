"""A tiny image-observation world for the REED/image-aug tests: a bright square moving on a
24x24 grayscale frame, its position the (linear-system) state."""

import numpy as np
import torch

from reedrl.data.replay import ReplayBuffer
from reedrl.rewards import RewardEnsemble, RewardModelConfig

SIDE, ACT = 24, 2
FRAME = (1, SIDE, SIDE)


def render(position: np.ndarray, t: int) -> np.ndarray:
    """A 4x4 square at ``position`` in [0, 1]^2; pixel (0, 0) stores t mod 256 (for index checks)."""
    frame = np.full(FRAME, 20, np.uint8)
    row, col = (np.clip(position, 0, 1) * (SIDE - 5)).astype(int) + 1
    frame[0, row : row + 4, col : col + 4] = 230
    frame[0, 0, 0] = t % 256
    return frame


def frame_buffer(steps: int = 250, episode_length: int = 60, seed: int = 0, end_with_episode: bool = False) -> ReplayBuffer:
    """``steps`` transitions; the last episode is still running unless ``end_with_episode``."""
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(2, ACT, capacity=steps, frame_shape=FRAME)
    position = rng.uniform(0, 1, 2)
    t = 0
    for step in range(steps):
        action = rng.uniform(-1, 1, ACT).astype(np.float32)
        next_position = np.clip(position + 0.08 * action, 0, 1)
        end = (step + 1) % episode_length == 0 or (end_with_episode and step == steps - 1)
        frame, next_frame = render(position, t), render(next_position, t + 1)
        buffer.add(position.astype(np.float32), action, 0.0, 0.0, next_position.astype(np.float32), False, end,
                   frame=frame, next_frame=next_frame)
        t += 2 if end else 1  # an episode's last next frame has its own number
        position = rng.uniform(0, 1, 2) if end else next_position
    return buffer


def pixel_ensemble(seed: int = 0, **overrides) -> RewardEnsemble:
    config = RewardModelConfig(**{"obs": "pixels", "network": "saf", "hidden_units": 16, "state_embed_size": 6,
                                  "action_embed_size": 3, "image_channels": 4, **overrides})
    return RewardEnsemble(FRAME, ACT, config, "cpu", torch.Generator().manual_seed(seed))
