"""SURF's unlabelled pool: uniform pairs of stored-length segments, read back from the replay
buffer, FIFO-capped, dropped once the ring overwrites them, and checkpointed as positions."""

import numpy as np
import pytest

from reedrl.data.replay import ReplayBuffer
from reedrl.data.unlabelled import UnlabelledPool
from reedrl.errors import ConfigError


def filled_buffer(steps: int, capacity: int, episode: int = 20) -> ReplayBuffer:
    """obs[0] = the transition's global index, actions[0] = minus it."""
    buffer = ReplayBuffer(obs_dim=2, act_dim=1, capacity=capacity)
    for t in range(steps):
        obs = np.array([t, 0.5], np.float32)
        buffer.add(obs, np.array([-t], np.float32), 0.0, 0.0, obs, False, (t + 1) % episode == 0)
    return buffer


def test_pool_grows_across_draws_with_contiguous_segments_of_the_stored_length() -> None:
    buffer = filled_buffer(200, capacity=1000)
    pool = UnlabelledPool(capacity=500, stored_length=7)
    rng = np.random.default_rng(0)
    pool.draw(buffer, 30, rng)
    pool.draw(buffer, 20, rng)
    assert len(pool) == 50  # never cleared between sessions
    obs_1, act_1, obs_2, act_2 = pool.segments(buffer)
    assert obs_1.shape == (50, 7, 2) and act_2.shape == (50, 7, 1)
    for obs, act in ((obs_1, act_1), (obs_2, act_2)):
        t = obs[..., 0]
        np.testing.assert_array_equal(np.diff(t, axis=1), 1.0)  # consecutive steps
        np.testing.assert_array_equal(act[..., 0], -t)
        # inside one 20-step episode: a segment never straddles an episode boundary
        np.testing.assert_array_equal(t[:, 0] // 20, t[:, -1] // 20)
    assert not np.array_equal(obs_1, obs_2)


def test_pool_is_a_fifo_of_its_capacity() -> None:
    buffer = filled_buffer(200, capacity=1000)
    pool = UnlabelledPool(capacity=25, stored_length=5)
    rng = np.random.default_rng(1)
    pool.draw(buffer, 20, rng)
    first = pool.starts.copy()
    pool.draw(buffer, 20, rng)
    assert len(pool) == 25
    np.testing.assert_array_equal(pool.starts[:5], first[15:])  # the oldest 15 left


def test_pairs_overwritten_by_the_ring_are_dropped_and_global_starts_survive_wrap() -> None:
    buffer = filled_buffer(100, capacity=100)
    pool = UnlabelledPool(capacity=1000, stored_length=5)
    pool.draw(buffer, 40, np.random.default_rng(2))
    for t in range(100, 150):  # overwrite global steps 0..49
        obs = np.array([t, 0.5], np.float32)
        buffer.add(obs, np.array([-t], np.float32), 0.0, 0.0, obs, False, (t + 1) % 20 == 0)
    before = pool.starts.copy()
    pool.draw(buffer, 10, np.random.default_rng(3))  # drawn after the wrap: global starts >= 50
    obs_1, _, obs_2, _ = pool.segments(buffer)
    kept = before[before.min(axis=1) >= 50]
    assert len(pool) == len(kept) + 10 < 50
    np.testing.assert_array_equal(obs_1[:, 0, 0], pool.starts[:, 0])  # each read is the pair it names
    np.testing.assert_array_equal(obs_2[:, 0, 0], pool.starts[:, 1])


def test_pool_state_round_trips_and_validates() -> None:
    buffer = filled_buffer(100, capacity=1000)
    pool = UnlabelledPool(capacity=100, stored_length=5)
    pool.draw(buffer, 12, np.random.default_rng(4))
    restored = UnlabelledPool(capacity=100, stored_length=5)
    restored.load_state_dict(pool.state_dict())
    for a, b in zip(pool.segments(buffer), restored.segments(buffer), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="starts"):
        restored.load_state_dict({"starts": np.zeros(3, np.int64)})
    with pytest.raises(ConfigError, match="capacity"):
        UnlabelledPool(capacity=0, stored_length=5)
    with pytest.raises(ConfigError, match="no frames"):
        pool.segments(buffer, frames=True)
