import numpy as np
import pytest

from reedrl.data.frames import FrameStore
from reedrl.errors import ConfigError

SHAPE = (1, 2, 2)


def _fill(store: FrameStore, episode_lengths: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Add episodes whose frames are unique (value = a running counter); return the true
    (frame, next frame) of every transition in add order."""
    counter = 0
    frames, next_frames = [], []
    for length in episode_lengths:
        # One episode: length + 1 observations (the last is only ever a next obs).
        observations = [np.full(SHAPE, (counter + t) % 251, dtype=np.uint8) for t in range(length + 1)]
        counter += length + 1
        for t in range(length):
            is_end = t == length - 1
            store.add(observations[t], observations[t + 1] if is_end else None)
            frames.append(observations[t])
            next_frames.append(observations[t + 1])
    return np.stack(frames), np.stack(next_frames)


def _check_all(store: FrameStore, frames: np.ndarray, next_frames: np.ndarray, complete: bool):
    """Every buffer index holds the last `capacity` added transitions' frames and next frames."""
    size = len(store)
    global_index = np.arange(store.total_added - size, store.total_added)
    index = global_index % store.capacity
    np.testing.assert_array_equal(store.frames(index), frames[global_index])
    if not complete:  # the newest transition's next frame is still unknown
        keep = index != (store.total_added - 1) % store.capacity
        index, global_index = index[keep], global_index[keep]
    np.testing.assert_array_equal(store.next_frames(index), next_frames[global_index])


@pytest.mark.parametrize(
    "capacity, lengths",
    [
        (50, [7, 3, 10]),  # no wrap
        (10, [7, 3, 10, 1, 1, 4, 6]),  # several wraps, length-1 episodes
        (7, [2, 2, 2, 2, 2, 2, 2, 2, 5, 1]),  # more ends than the side array's first size
        (5, [13]),  # one episode longer than the ring
    ],
)
def test_next_frames_equal_true_next_frames_everywhere(capacity, lengths):
    store = FrameStore(capacity, SHAPE)
    frames, next_frames = _fill(store, lengths)
    _check_all(store, frames, next_frames, complete=True)


def test_checked_after_every_add_including_mid_episode():
    store = FrameStore(6, SHAPE)
    rng = np.random.default_rng(0)
    lengths = rng.integers(1, 5, size=12).tolist()
    all_frames, all_next = [], []
    counter = 0
    for length in lengths:
        for t in range(length):
            is_end = t == length - 1
            frame = np.full(SHAPE, counter % 251, dtype=np.uint8)
            nxt = np.full(SHAPE, (counter + 1) % 251, dtype=np.uint8)
            store.add(frame, nxt if is_end else None)
            all_frames.append(frame)
            all_next.append(nxt)
            counter += 1 + int(is_end)  # an episode's final next obs has its own value
            _check_all(store, np.stack(all_frames), np.stack(all_next), complete=is_end)


def test_newest_mid_episode_next_frame_raises():
    store = FrameStore(4, SHAPE)
    store.add(np.zeros(SHAPE, np.uint8), None)
    with pytest.raises(ValueError, match="newest"):
        store.next_frames(np.array([0]))
    store.add(np.ones(SHAPE, np.uint8), None)
    np.testing.assert_array_equal(store.next_frames(np.array([0])), np.ones((1, *SHAPE)))


def test_index_shapes_are_kept():
    store = FrameStore(10, SHAPE)
    frames, next_frames = _fill(store, [10])
    index = np.array([[0, 3], [9, 4]])
    assert store.frames(index).shape == (2, 2, *SHAPE)
    np.testing.assert_array_equal(store.next_frames(index), next_frames[index])


def test_save_load_roundtrip_keeps_adding_correctly(tmp_path):
    store = FrameStore(8, SHAPE)
    frames, next_frames = _fill(store, [3, 1, 1, 1, 5, 2])  # wrapped, side array grown
    store.save(tmp_path / "frames")
    loaded = FrameStore.load(tmp_path / "frames")
    assert loaded.total_added == store.total_added
    _check_all(loaded, frames, next_frames, complete=True)
    # Both copies continue identically.
    more = [np.full(SHAPE, 200 + i, np.uint8) for i in range(4)]
    for s in (store, loaded):
        for i in range(3):
            s.add(more[i], more[i + 1] if i == 2 else None)
    index = np.arange(8)
    np.testing.assert_array_equal(loaded.frames(index), store.frames(index))
    np.testing.assert_array_equal(loaded.next_frames(index), store.next_frames(index))


def test_memory_for_one_million_3x50x50_frames_is_under_8_gb():
    # Extrapolate from a small store holding 1000-step episodes (the DMC horizon).
    capacity = 4000
    store = FrameStore(capacity, (3, 50, 50))
    frame = np.zeros((3, 50, 50), np.uint8)
    for i in range(2 * capacity):  # wrapped once: the side array has reached its steady size
        store.add(frame, frame if i % 1000 == 999 else None)
    per_transition = store.nbytes / capacity
    assert per_transition * 1_000_000 < 8e9
    # Frames are stored once: little more than one frame per transition.
    assert per_transition < 1.01 * 3 * 50 * 50


def test_bad_input_raises():
    with pytest.raises(ConfigError, match="capacity"):
        FrameStore(0, SHAPE)
    store = FrameStore(3, SHAPE)
    with pytest.raises(ValueError, match="uint8"):
        store.add(np.zeros(SHAPE, np.float32), None)
    with pytest.raises(ValueError, match="next_frame"):
        store.add(np.zeros(SHAPE, np.uint8), np.zeros((3, 2, 2), np.uint8))
    with pytest.raises(ValueError, match="out of range"):
        store.frames(np.array([2]))


def test_bytes_per_transition_is_one_frame_plus_a_little_for_episode_ends():
    # DMC: 1000-step episodes, 3x50x50 RGB. A wrapped store has its steady side-array size.
    store = FrameStore(3000, (3, 50, 50))
    frame = np.zeros((3, 50, 50), np.uint8)
    for i in range(2 * 3000):
        store.add(frame, frame if i % 1000 == 999 else None)
    frame_bytes = 3 * 50 * 50
    # one frame a step, plus (1/1000 of a frame + 4-byte slot index + 8-byte owner) per step
    assert store.bytes_per_transition == pytest.approx(frame_bytes + 4 + frame_bytes / 1000 + 8 / 1000, rel=1e-3)
    assert 1_000_000 * store.bytes_per_transition < 8e9  # the paper's 1M-step buffer fits in 8 GB
    assert store.stored.dtype == np.uint8 and store.stored.flags.c_contiguous
    assert store.stored.shape == (3000, 3, 50, 50)  # (N, C, H, W), channels first
