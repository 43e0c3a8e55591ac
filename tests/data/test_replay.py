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


# ---------------------------------------------------------------------- frames (pixel reward model)
FRAME = (3, 4, 4)


def frame_of(t: int) -> np.ndarray:
    """The frame of observation t (obs[0] = t): every pixel t mod 256, so frames are checkable."""
    return np.full(FRAME, t % 256, np.uint8)


def fill_with_frames(buffer: ReplayBuffer, steps: int, episode_length: int) -> None:
    """As `fill`, plus frames: transition t's frame shows t and its next frame t + 1."""
    for t in range(steps):
        obs = np.full(buffer.obs_dim, t, np.float32)
        end = (t + 1) % episode_length == 0
        buffer.add(obs, np.full(buffer.act_dim, t, np.float32), 0.0, float(t), obs + 1, False, end,
                   frame=frame_of(t), next_frame=frame_of(t + 1))


def test_frames_sit_at_the_buffer_index_of_their_transition():
    buffer = ReplayBuffer(obs_dim=2, act_dim=1, capacity=10, frame_shape=FRAME)
    fill_with_frames(buffer, steps=23, episode_length=4)  # wrapped; episode ends stored once each
    frames = buffer.frames
    assert frames is not None and frames.total_added == buffer.total_added == 23
    index = np.arange(10)
    t = buffer.obs[index, 0].astype(int)
    np.testing.assert_array_equal(frames.frames(index)[:, 0, 0, 0], t % 256)
    known = frames.next_frame_known(index)
    assert known.sum() == 9 and not known[22 % 10]  # the newest, mid-episode: rendered, not stored
    np.testing.assert_array_equal(frames.next_frames(index[known])[:, 0, 0, 0], (t[known] + 1) % 256)
    assert frames.stored.shape == (10, *FRAME) and frames.stored.dtype == np.uint8
    # frames are stored once: the store holds one frame per slot (+ a small end-of-episode array)
    assert frames.stored.base is not None  # a view on the ring, not a copy


def test_segments_carry_the_frames_of_their_steps():
    buffer = ReplayBuffer(obs_dim=2, act_dim=1, capacity=100, frame_shape=FRAME)
    fill_with_frames(buffer, steps=60, episode_length=20)
    segments = buffer.sample_segments(30, length=5, rng=np.random.default_rng(0))
    assert segments.frames is not None and segments.frames.shape == (30, 5, *FRAME)
    assert segments.frames.dtype == np.uint8
    np.testing.assert_array_equal(segments.frames[:, :, 0, 0, 0], segments.obs[:, :, 0].astype(int) % 256)
    np.testing.assert_array_equal(segments.subset(np.array([3, 1])).frames, segments.frames[[3, 1]])
    # a state buffer's segments have none
    assert ReplayBuffer(2, 1, 100).frames is None


def test_relabel_with_frames_hands_the_reward_function_frame_chunks():
    buffer = ReplayBuffer(obs_dim=2, act_dim=1, capacity=10, frame_shape=FRAME)
    fill_with_frames(buffer, steps=17, episode_length=5)
    seen = []

    def reward(frames: np.ndarray, actions: np.ndarray) -> np.ndarray:
        seen.append((frames.dtype, frames.shape))
        return frames[:, 0, 0, 0].astype(np.float32) * 10 + actions[:, 0]

    buffer.relabel(reward, chunk_size=4, frames=True)
    assert seen == [(np.uint8, (4, *FRAME))] * 2 + [(np.uint8, (2, *FRAME))]
    np.testing.assert_array_equal(buffer.rewards, buffer.obs[:, 0] * 11)
    with pytest.raises(ValueError, match="no frames"):
        ReplayBuffer(2, 1, 10).relabel(reward, frames=True)


def test_frames_are_required_and_survive_save_load(tmp_path):
    buffer = ReplayBuffer(obs_dim=2, act_dim=1, capacity=8, frame_shape=FRAME)
    obs = np.zeros(2, np.float32)
    with pytest.raises(ValueError, match="frame"):
        buffer.add(obs, np.zeros(1, np.float32), 0.0, 0.0, obs, False, False)
    with pytest.raises(ValueError, match="next_frame"):
        buffer.add(obs, np.zeros(1, np.float32), 0.0, 0.0, obs, False, True, frame=frame_of(0))
    assert buffer.total_added == 0  # a rejected add stores nothing
    fill_with_frames(buffer, steps=13, episode_length=3)
    buffer.save(tmp_path / "buffer")
    loaded = ReplayBuffer.load(tmp_path / "buffer")
    assert loaded.frames is not None
    index = np.arange(8)
    np.testing.assert_array_equal(loaded.frames.frames(index), buffer.frames.frames(index))
    known = buffer.frames.next_frame_known(index)
    np.testing.assert_array_equal(loaded.frames.next_frames(index[known]), buffer.frames.next_frames(index[known]))
    # a state buffer saves no frames and loads without
    ReplayBuffer(2, 1, 4).save(tmp_path / "state")
    assert not (tmp_path / "state" / "frames").exists()
    assert ReplayBuffer.load(tmp_path / "state").frames is None


def test_bonuses_are_stored_relabelled_after_wrap_and_saved(tmp_path):
    buffer = ReplayBuffer(obs_dim=2, act_dim=1, capacity=10, bonuses=True)
    for t in range(23):  # wraps twice
        obs = np.full(2, t, np.float32)
        buffer.add(obs, np.zeros(1, np.float32), 0.0, 0.0, obs, False, (t + 1) % 5 == 0, bonus=-float(t))
    np.testing.assert_array_equal(buffer.bonuses, -buffer.obs[:, 0])  # add writes each row's bonus
    buffer.relabel_with_bonus(lambda obs, act: (obs[:, 0] * 2, obs[:, 0] + 0.5), chunk_size=3)
    np.testing.assert_array_equal(buffer.rewards, buffer.obs[:, 0] * 2)
    np.testing.assert_array_equal(buffer.bonuses, buffer.obs[:, 0] + 0.5)
    batch = buffer.gather(np.array([4, 1]))
    np.testing.assert_array_equal(batch["rewards"], buffer.rewards[[4, 1]])

    buffer.save(tmp_path / "buf")
    loaded = ReplayBuffer.load(tmp_path / "buf")
    np.testing.assert_array_equal(loaded.bonuses, buffer.bonuses)
    np.testing.assert_array_equal(loaded.rewards, buffer.rewards)


def test_a_buffer_without_bonuses_refuses_a_bonus_relabel_and_loads_without_them(tmp_path):
    buffer = ReplayBuffer(obs_dim=1, act_dim=1, capacity=10)
    fill(buffer, steps=4, episode_length=2)
    assert buffer.bonuses is None
    with pytest.raises(ValueError, match="stores no bonuses"):
        buffer.relabel_with_bonus(lambda obs, act: (obs[:, 0], obs[:, 0]))
    buffer.save(tmp_path / "buf")
    meta = tmp_path / "buf" / "meta.json"
    # a checkpoint written before bonuses existed has no "bonuses" key
    meta.write_text(meta.read_text().replace(', "bonuses": false', ""))
    assert "bonuses" not in meta.read_text()
    assert ReplayBuffer.load(tmp_path / "buf").bonuses is None


def test_an_episode_leaves_the_index_the_moment_its_first_row_is_overwritten():
    """Mid-episode, the running episode overwrites an older complete one: that episode must
    stop being read at once (segments, REED's pairs, the teacher's reference returns), not when
    the running episode ends."""
    buffer = ReplayBuffer(2, 1, capacity=10)
    lengths = [4, 5]  # global rows 0-3 and 4-8; the third episode starts at global row 9
    t = 0
    for length in lengths:
        for i in range(length):
            buffer.add(np.full(2, t, np.float32), np.zeros(1, np.float32), 0.0, float(t), np.full(2, t + 1, np.float32),
                       False, i == length - 1)
            t += 1
    for _ in range(2):  # rows 9 and 10 of the running episode: 10 overwrites ring row 0 (episode 0)
        buffer.add(np.full(2, t, np.float32), np.zeros(1, np.float32), 0.0, float(t), np.full(2, t + 1, np.float32), False, False)
        t += 1
    assert buffer.num_episodes == 1
    np.testing.assert_array_equal(buffer.recent_episode_returns(10), [4 + 5 + 6 + 7 + 8])
    segments = buffer.sample_segments(50, 4, np.random.default_rng(0))
    assert set(np.unique(segments.obs[:, :, 0])) <= set(range(4, 9))
    index, target = buffer.future_pairs(2)
    starts = buffer.obs[index, 0]
    ends = buffer.next_obs[target, 0]
    np.testing.assert_array_equal(ends - starts, 2)  # no pair across an episode boundary
    assert 0 not in starts and 1 not in starts  # episode 0 is gone
