import numpy as np
import pytest

from reedrl.data.replay import ReplayBuffer
from reedrl.errors import ConfigError


def fill(buffer: ReplayBuffer, steps: int, episode_length: int) -> None:
    """Transition t has obs[0] = t (global index), true reward t, action t."""
    for t in range(steps):
        obs = np.full(buffer.obs_dim, t, np.float32)
        buffer.add(obs, np.full(buffer.act_dim, t, np.float32), 0.0, float(t), obs + 1, False, (t + 1) % episode_length == 0)


def test_relabel_covers_the_whole_wrapped_buffer():
    buffer = ReplayBuffer(obs_dim=3, act_dim=2, capacity=10)
    fill(buffer, steps=23, episode_length=5)  # wrapped twice; write index is 3
    buffer.relabel(lambda obs, act: obs[:, 0] * 2 + act[:, 1], chunk_size=4)
    np.testing.assert_array_equal(buffer.rewards, buffer.obs[:, 0] * 3)
    # every slot holds one of the 10 most recent transitions, including those behind the write index
    assert sorted(buffer.obs[:, 0].astype(int)) == list(range(13, 23))
    assert np.all(buffer.rewards == buffer.obs[:, 0] * 3)


def test_relabel_partial_buffer_leaves_empty_slots():
    buffer = ReplayBuffer(obs_dim=1, act_dim=1, capacity=10)
    fill(buffer, steps=4, episode_length=2)
    buffer.relabel(lambda obs, act: np.ones(len(obs), np.float32))
    np.testing.assert_array_equal(buffer.rewards, [1, 1, 1, 1, 0, 0, 0, 0, 0, 0])


def test_segments_stay_inside_one_episode_and_cover_every_offset():
    buffer = ReplayBuffer(obs_dim=2, act_dim=1, capacity=1000)
    fill(buffer, steps=300, episode_length=100)
    rng = np.random.default_rng(0)
    segments = buffer.sample_segments(4000, length=10, rng=rng)
    first = segments.obs[:, 0, 0].astype(int)
    steps = segments.obs[:, :, 0].astype(int)
    np.testing.assert_array_equal(steps, first[:, None] + np.arange(10))  # consecutive
    assert np.all(first // 100 == (first + 9) // 100)  # never crosses an episode boundary
    offsets = first % 100
    assert offsets.min() == 0 and offsets.max() == 90  # uniform over [0, T - l], ends not clamped
    counts = np.bincount(offsets, minlength=91)
    assert counts.min() > 10  # no offset starved (4000 draws / 91 offsets ~ 44 each)
    np.testing.assert_array_equal(segments.true_rewards, steps)


def test_segments_after_wrap_use_only_fully_stored_episodes():
    buffer = ReplayBuffer(obs_dim=1, act_dim=1, capacity=250)
    fill(buffer, steps=400, episode_length=100)  # episodes 0..3; 0 and 1 are (partly) overwritten
    assert buffer.num_episodes == 2
    segments = buffer.sample_segments(500, length=20, rng=np.random.default_rng(1))
    first = segments.obs[:, 0, 0]
    assert first.min() >= 200
    assert np.all(np.diff(segments.obs[:, :, 0], axis=1) == 1)  # contiguous across the ring's end


def test_recent_episodes_limits_the_pool():
    buffer = ReplayBuffer(obs_dim=1, act_dim=1, capacity=1000)
    fill(buffer, steps=500, episode_length=50)
    segments = buffer.sample_segments(300, length=5, rng=np.random.default_rng(2), recent_episodes=2)
    assert segments.obs[:, 0, 0].min() >= 400
    np.testing.assert_allclose(buffer.recent_episode_returns(2), [sum(range(400, 450)), sum(range(450, 500))])


def test_save_load_roundtrip(tmp_path):
    buffer = ReplayBuffer(obs_dim=2, act_dim=1, capacity=30)
    fill(buffer, steps=47, episode_length=10)
    buffer.save(tmp_path / "buf")
    loaded = ReplayBuffer.load(tmp_path / "buf")
    for name in ("obs", "actions", "rewards", "true_rewards", "next_obs", "terminated"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(buffer, name))
    a = buffer.sample_segments(5, 4, np.random.default_rng(3))
    b = loaded.sample_segments(5, 4, np.random.default_rng(3))
    np.testing.assert_array_equal(a.obs, b.obs)
    assert loaded.total_added == 47


def test_bad_capacity_and_empty_sampling():
    with pytest.raises(ConfigError, match="capacity"):
        ReplayBuffer(1, 1, 0)
    with pytest.raises(RuntimeError, match="no complete episode"):
        ReplayBuffer(1, 1, 10).sample_segments(1, 5, np.random.default_rng(0))


def test_future_pairs_stay_in_episode_and_include_the_running_one():
    buffer = ReplayBuffer(obs_dim=1, act_dim=1, capacity=25)
    fill(buffer, steps=43, episode_length=10)  # episodes 20-29, 30-39 complete; 40-42 running; 18-19 partial
    i, j = buffer.future_pairs(k=1)
    assert sorted(buffer.obs[i, 0].astype(int)) == list(range(20, 43))
    np.testing.assert_array_equal(buffer.next_obs[j, 0], buffer.obs[i, 0] + 1)
    i, j = buffer.future_pairs(k=3)
    starts = buffer.obs[i, 0].astype(int)
    assert sorted(starts) == [*range(20, 28), *range(30, 38), 40]
    np.testing.assert_array_equal(buffer.next_obs[j, 0], starts + 3)  # s_{t+3}
