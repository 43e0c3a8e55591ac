"""Checkpoints of the buffer rewrite only the chunks that ``add`` touched since the last one."""

import json

import numpy as np
import pytest

from reedrl.data import ring_files
from reedrl.data.replay import ReplayBuffer
from tests.data.test_replay import FRAME, fill, fill_with_frames

CAPACITY = 100


@pytest.fixture(autouse=True)
def small_chunks(monkeypatch):
    # obs rows of 3 float32 (12 bytes): 10 rows per chunk, 10 chunks over the capacity
    monkeypatch.setattr(ring_files, "CHUNK_BYTES", 120)


def inode(folder, name, chunk):
    return (folder / f"{name}.{chunk:05d}.npy").stat().st_ino


def assert_same_buffer(a: ReplayBuffer, b: ReplayBuffer) -> None:
    for name in ("obs", "actions", "rewards", "true_rewards", "next_obs", "terminated"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert (a.total_added, a._episodes, a._episode_start) == (b.total_added, b._episodes, b._episode_start)


def test_unchanged_chunks_are_linked_and_written_ones_rewritten(tmp_path):
    buffer = ReplayBuffer(obs_dim=3, act_dim=2, capacity=CAPACITY)
    fill(buffer, steps=45, episode_length=10)
    buffer.save(tmp_path / "a")
    assert json.loads((tmp_path / "a" / "obs.chunks.json").read_text())["rows_per_chunk"] == 10
    for t in range(45, 52):  # touches chunk 4 (rows 40-49) and starts chunk 5
        obs = np.full(3, t, np.float32)
        buffer.add(obs, np.zeros(2, np.float32), 0.0, float(t), obs + 1, False, False)
    buffer.relabel(lambda obs, act: obs[:, 0] * 2)  # rewards change everywhere: saved whole
    buffer.save(tmp_path / "b", previous=tmp_path / "a")
    a, b = tmp_path / "a", tmp_path / "b"
    for chunk in range(4):
        assert inode(a, "obs", chunk) == inode(b, "obs", chunk)  # shared, not written again
    assert inode(a, "obs", 4) != inode(b, "obs", 4)
    assert not (a / "obs.00005.npy").exists() and (b / "obs.00005.npy").exists()
    assert_same_buffer(ReplayBuffer.load(b), buffer)


def test_writes_across_the_wrap_mark_both_ends_dirty(tmp_path):
    buffer = ReplayBuffer(obs_dim=3, act_dim=2, capacity=CAPACITY)
    fill(buffer, steps=95, episode_length=10)
    buffer.save(tmp_path / "a")
    fill_more = range(95, 112)  # ring rows 95-99 and 0-11: chunks 9, 0 and 1
    for t in fill_more:
        obs = np.full(3, t, np.float32)
        buffer.add(obs, np.zeros(2, np.float32), 0.0, float(t), obs + 1, False, (t + 1) % 10 == 0)
    buffer.save(tmp_path / "b", previous=tmp_path / "a")
    shared = [c for c in range(10) if inode(tmp_path / "a", "obs", c) == inode(tmp_path / "b", "obs", c)]
    assert shared == [2, 3, 4, 5, 6, 7, 8]
    assert_same_buffer(ReplayBuffer.load(tmp_path / "b"), buffer)


def test_a_full_lap_since_the_previous_save_rewrites_everything(tmp_path):
    buffer = ReplayBuffer(obs_dim=3, act_dim=2, capacity=CAPACITY)
    fill(buffer, steps=100, episode_length=10)
    buffer.save(tmp_path / "a")
    fill(buffer, steps=100, episode_length=10)  # the same values again, but a whole lap written
    buffer.save(tmp_path / "b", previous=tmp_path / "a")
    assert all(inode(tmp_path / "a", "obs", c) != inode(tmp_path / "b", "obs", c) for c in range(10))


def test_the_previous_checkpoint_can_be_deleted_afterwards(tmp_path):
    import shutil

    buffer = ReplayBuffer(obs_dim=3, act_dim=2, capacity=CAPACITY)
    fill(buffer, steps=60, episode_length=10)
    buffer.save(tmp_path / "a")
    fill(buffer, steps=3, episode_length=10)
    buffer.save(tmp_path / "b", previous=tmp_path / "a")
    shutil.rmtree(tmp_path / "a")
    assert_same_buffer(ReplayBuffer.load(tmp_path / "b"), buffer)


def test_a_foreign_or_missing_previous_save_is_ignored(tmp_path):
    other = ReplayBuffer(obs_dim=3, act_dim=2, capacity=CAPACITY * 2)
    fill(other, steps=30, episode_length=10)
    other.save(tmp_path / "other")
    buffer = ReplayBuffer(obs_dim=3, act_dim=2, capacity=CAPACITY)
    fill(buffer, steps=30, episode_length=10)
    buffer.save(tmp_path / "b", previous=tmp_path / "other")  # another capacity: not linked
    buffer.save(tmp_path / "c", previous=tmp_path / "missing")
    for folder in ("b", "c"):
        assert inode(tmp_path / "other", "obs", 0) != inode(tmp_path / folder, "obs", 0)
        assert_same_buffer(ReplayBuffer.load(tmp_path / folder), buffer)


def test_checkpoints_written_before_chunking_still_load(tmp_path):
    buffer = ReplayBuffer(obs_dim=3, act_dim=2, capacity=CAPACITY)
    fill(buffer, steps=37, episode_length=10)
    buffer.save(tmp_path / "new")
    old = tmp_path / "old"
    old.mkdir()
    (old / "meta.json").write_text((tmp_path / "new" / "meta.json").read_text())
    for name in ("obs", "actions", "rewards", "true_rewards", "next_obs", "terminated"):
        np.save(old / f"{name}.npy", getattr(buffer, name)[:37])  # the single-file format
    assert_same_buffer(ReplayBuffer.load(old), buffer)


def test_frames_are_chunked_and_linked_too(tmp_path, monkeypatch):
    monkeypatch.setattr(ring_files, "CHUNK_BYTES", 5 * int(np.prod(FRAME)))  # 5 frames per chunk
    buffer = ReplayBuffer(obs_dim=2, act_dim=1, capacity=40, frame_shape=FRAME)
    fill_with_frames(buffer, steps=23, episode_length=6)
    buffer.save(tmp_path / "a")
    fill_with_frames(buffer, steps=4, episode_length=6)  # rows 23-26: chunks 4 and 5
    buffer.save(tmp_path / "b", previous=tmp_path / "a")
    a, b = tmp_path / "a" / "frames", tmp_path / "b" / "frames"
    assert [inode(a, "frames", c) == inode(b, "frames", c) for c in range(5)] == [True] * 4 + [False]
    loaded = ReplayBuffer.load(tmp_path / "b")
    index = np.arange(len(buffer))
    np.testing.assert_array_equal(loaded.frames.frames(index), buffer.frames.frames(index))
    known = buffer.frames.next_frame_known(index)
    np.testing.assert_array_equal(loaded.frames.next_frames(index[known]), buffer.frames.next_frames(index[known]))
