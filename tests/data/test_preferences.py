import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from reedrl.data.preferences import PreferenceDataset, _Column
from reedrl.data.segments import SegmentPairs, Segments
from reedrl.errors import ConfigError, RunDirectoryError

OBS, ACT, LENGTH = 3, 2, 4


def _pairs(count: int, offset: float = 0.0, rewards: bool = True) -> SegmentPairs:
    """Distinct, recognisable contents: values encode (offset, pair, step)."""

    def segments(sign: float) -> Segments:
        base = sign * (offset + np.arange(count, dtype=np.float32))[:, None, None]
        obs = base + np.arange(LENGTH * OBS, dtype=np.float32).reshape(1, LENGTH, OBS) / 100
        actions = (
            base[:, :, :1]
            + np.arange(LENGTH * ACT, dtype=np.float32).reshape(1, LENGTH, ACT) / 1000
        )
        true = obs.sum(-1) if rewards else np.full((count, LENGTH), np.nan, np.float32)
        starts = (np.arange(count) + int(offset) * 10).astype(np.int64)
        return Segments(
            obs.astype(np.float32), actions.astype(np.float32), true.astype(np.float32), starts
        )

    return SegmentPairs(segments(1.0), segments(-1.0))


def _filled(path: Path) -> PreferenceDataset:
    ds = PreferenceDataset.create(path, OBS, ACT, LENGTH)
    ds.append(_pairs(3), np.array([1.0, np.nan, 0.5]), step=1000, session=0, teacher="oracle")
    ds.append(
        _pairs(2, offset=10, rewards=False),
        np.array([0.0, 1.0]),
        step=2000,
        session=1,
        teacher="alice",
    )
    return ds


def test_append_then_reopen_roundtrip(tmp_path: Path) -> None:
    path = tmp_path / "preferences.log"
    written = _filled(path)
    written.close()
    ds = PreferenceDataset.open(path)
    assert (ds.num_queries, ds.num_labelled, len(ds)) == (5, 4, 4)
    assert (ds.obs_dim, ds.act_dim, ds.segment_length) == (OBS, ACT, LENGTH)
    np.testing.assert_array_equal(ds.session_labels(0), [1.0, np.nan, 0.5])
    np.testing.assert_array_equal(ds.session_labels(1), [0.0, 1.0])
    assert ds.session_labels(7).shape == (0,)
    for a, b in zip(written.training_arrays(), ds.training_arrays(), strict=True):
        np.testing.assert_array_equal(a, b)
    # A resumed session continues its query indices.
    ds.append(_pairs(1, offset=20), np.array([0.0]), step=2100, session=1, teacher="alice")
    np.testing.assert_array_equal(PreferenceDataset.open(path).session_labels(1), [0.0, 1.0, 0.0])


def test_skipped_queries_are_stored_but_not_training_data(tmp_path: Path) -> None:
    ds = _filled(tmp_path / "p.log")
    obs_1, act_1, obs_2, act_2, labels = ds.training_arrays()
    np.testing.assert_array_equal(labels, [1.0, 0.5, 0.0, 1.0])
    assert (
        obs_1.shape == (4, LENGTH, OBS)
        and act_2.shape == (4, LENGTH, ACT)
        and obs_1.dtype == np.float32
    )
    expected = _pairs(3).first.obs[[0, 2]]  # pair 1 of session 0 was skipped
    np.testing.assert_array_equal(obs_1[:2], expected)
    np.testing.assert_array_equal(obs_2[2:], _pairs(2, offset=10).second.obs)
    assert ds.num_queries == 5 and np.isnan(ds.labels).sum() == 1


def test_each_append_is_on_disk_before_close(tmp_path: Path) -> None:
    path = tmp_path / "p.log"
    ds = _filled(path)  # still open for writing
    assert PreferenceDataset.open(path).num_queries == 5
    ds.close()


@pytest.mark.parametrize("cut", [1, 7, 16, 30, "record"])
def test_torn_last_record_is_dropped_and_overwritten(tmp_path: Path, cut: int | str) -> None:
    path = tmp_path / "p.log"
    ds = PreferenceDataset.create(path, OBS, ACT, LENGTH)
    ds.append(_pairs(3), np.array([1.0, 0.0, 1.0]), step=10, session=0, teacher="oracle")
    first_end = path.stat().st_size
    ds.append(_pairs(2, offset=5), np.array([0.0, 0.0]), step=20, session=1, teacher="oracle")
    ds.close()
    size = path.stat().st_size
    keep = first_end + 5 if cut == "record" else size - int(cut)  # "record": only the tag survived
    with open(path, "r+b") as f:
        f.truncate(keep)
    resumed = PreferenceDataset.open(path)
    assert resumed.num_queries == 3
    np.testing.assert_array_equal(resumed.session_labels(0), [1.0, 0.0, 1.0])
    resumed.append(_pairs(1, offset=9), np.array([0.5]), step=30, session=1, teacher="oracle")
    resumed.close()
    again = PreferenceDataset.open(path)
    assert again.num_queries == 4
    np.testing.assert_array_equal(again.session_labels(1), [0.5])
    np.testing.assert_array_equal(again.training_arrays()[0][-1], _pairs(1, offset=9).first.obs[0])


def test_zero_filled_tail_counts_as_torn(tmp_path: Path) -> None:
    path = tmp_path / "p.log"
    _filled(path).close()
    with open(path, "ab") as f:
        f.write(b"\0" * 100)  # what a power loss can leave after an unfinished append
    assert PreferenceDataset.open(path).num_queries == 5


def test_corruption_before_the_end_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "p.log"
    _filled(path).close()
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside the first record, a complete second record follows
    path.write_bytes(bytes(data))
    with pytest.raises(RunDirectoryError, match="corrupt"):
        PreferenceDataset.open(path)


@pytest.mark.parametrize(
    "content", [b"", b"hello world, not a log", b'{"format": "json"}', b"REEDRLPF" + b"\xff" * 8]
)
def test_foreign_files_are_rejected(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "p.log"
    path.write_bytes(content)
    with pytest.raises(RunDirectoryError, match="preference log"):
        PreferenceDataset.open(path)
    with pytest.raises(RunDirectoryError):
        PreferenceDataset.create(path, OBS, ACT, LENGTH)
    with pytest.raises(RunDirectoryError, match="no preference log"):
        PreferenceDataset.open(tmp_path / "missing.log")


def test_create_refuses_an_existing_log_with_data(tmp_path: Path) -> None:
    path = tmp_path / "p.log"
    PreferenceDataset.create(path, OBS, ACT, LENGTH)
    assert PreferenceDataset.create(path, OBS, ACT, LENGTH).num_queries == 0  # empty: reused
    with pytest.raises(RunDirectoryError, match="segment_length"):
        PreferenceDataset.create(path, OBS, ACT, LENGTH + 1)
    _filled(tmp_path / "q.log").close()
    with pytest.raises(RunDirectoryError, match="already holds 5"):
        PreferenceDataset.create(tmp_path / "q.log", OBS, ACT, LENGTH)


def test_second_writer_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "p.log"
    first = _filled(path)
    second = PreferenceDataset.open(path)
    with pytest.raises(RunDirectoryError, match="another process|changed on disk"):
        second.append(_pairs(1), np.array([1.0]), step=0, session=2, teacher="x")
    first.close()


def test_export_npz_holds_every_query(tmp_path: Path) -> None:
    ds = _filled(tmp_path / "p.log")
    out = tmp_path / "export.npz"
    ds.export_npz(out)
    with np.load(out) as data:
        np.testing.assert_array_equal(data["labels"], [1.0, np.nan, 0.5, 0.0, 1.0])
        np.testing.assert_array_equal(data["steps"], [1000] * 3 + [2000] * 2)
        np.testing.assert_array_equal(data["sessions"], [0, 0, 0, 1, 1])
        np.testing.assert_array_equal(data["query_indices"], [0, 1, 2, 0, 1])
        assert list(data["teachers"]) == ["oracle"] * 3 + ["alice"] * 2
        np.testing.assert_array_equal(data["obs_1"][:3], _pairs(3).first.obs)
        np.testing.assert_array_equal(data["act_2"][3:], _pairs(2, offset=10).second.actions)
        np.testing.assert_array_equal(data["true_rewards_1"][:3], _pairs(3).first.true_rewards)
        assert np.isnan(data["true_rewards_2"][3:]).all()  # a human teacher: unknown
        np.testing.assert_array_equal(data["start_indices_2"][3:], [100, 101])
        assert int(data["segment_length"]) == LENGTH
    assert not (tmp_path / "export.npz.tmp").exists()


def test_in_memory_dataset_behaves_the_same() -> None:
    ds = PreferenceDataset.in_memory(OBS, ACT, LENGTH)
    ds.append(_pairs(3), np.array([1.0, np.nan, 0.5]), step=1000, session=0, teacher="oracle")
    assert (ds.num_queries, ds.num_labelled) == (3, 2)
    np.testing.assert_array_equal(ds.training_arrays()[4], [1.0, 0.5])


def test_bad_appends_are_rejected_and_leave_nothing(tmp_path: Path) -> None:
    path = tmp_path / "p.log"
    ds = PreferenceDataset.create(path, OBS, ACT, LENGTH)
    with pytest.raises(ConfigError, match="labels"):
        ds.append(_pairs(2), np.array([1.0, 2.0]), step=0, session=0, teacher="t")
    with pytest.raises(ConfigError, match="labels"):
        ds.append(_pairs(2), np.array([1.0]), step=0, session=0, teacher="t")
    with pytest.raises(ConfigError, match="teacher"):
        ds.append(_pairs(2), np.array([1.0, 0.0]), step=0, session=0, teacher="")
    with pytest.raises(ConfigError, match="session"):
        ds.append(_pairs(2), np.array([1.0, 0.0]), step=0, session=-1, teacher="t")
    wrong = PreferenceDataset.in_memory(OBS + 1, ACT, LENGTH)
    with pytest.raises(ConfigError, match="obs"):
        wrong.append(_pairs(2), np.array([1.0, 0.0]), step=0, session=0, teacher="t")
    ds.close()
    assert PreferenceDataset.open(path).num_queries == 0


def test_columns_grow_geometrically() -> None:
    column = _Column((2,), np.float32)
    buffers = set()
    for i in range(1000):
        column.extend(np.full((1, 2), i, np.float32))
        buffers.add(id(column._data))
    assert len(buffers) <= 8  # 16, 32, ..., 1024: O(log n) reallocations, not O(n)
    np.testing.assert_array_equal(column.values[:, 0], np.arange(1000))


_CHILD = """
import os, signal, sys
sys.path.insert(0, {src!r}); sys.path.insert(0, {tests!r})
import numpy as np
from test_preferences import _pairs
from reedrl.data.preferences import PreferenceDataset

class KillingFile:
    # Writes the first half of the chosen write call, then SIGKILLs the process.
    def __init__(self, f, kill_at):
        self.f, self.calls, self.kill_at = f, 0, kill_at
    def write(self, data):
        self.calls += 1
        if self.calls == self.kill_at:
            data = bytes(data)
            self.f.write(data[: len(data) // 2])
            self.f.flush()
            os.kill(os.getpid(), signal.SIGKILL)
        return self.f.write(data)
    def __getattr__(self, name):
        return getattr(self.f, name)

ds = PreferenceDataset.open({path!r})
for i in range(2):
    ds.append(_pairs(50, offset=i), np.full(50, i % 2, np.float32), step=i, session=i, teacher="t")
ds._file = KillingFile(ds._writer(), {kill_at})
ds.append(_pairs(50, offset=2), np.zeros(50, np.float32), step=2, session=2, teacher="t")
"""


@pytest.mark.parametrize(
    "kill_at", [1, 2, 6, 12]
)  # record header, meta, true_rewards_1, labels (the last write)
def test_sigkill_mid_append_never_corrupts_earlier_records(tmp_path: Path, kill_at: int) -> None:
    path = tmp_path / "p.log"
    PreferenceDataset.create(path, OBS, ACT, LENGTH).close()
    child = _CHILD.format(
        src=str(Path(__file__).resolve().parents[2] / "src"),
        tests=str(Path(__file__).parent),
        path=str(path),
        kill_at=kill_at,
    )
    result = subprocess.run([sys.executable, "-c", child], capture_output=True, timeout=60)
    assert result.returncode == -signal.SIGKILL, result.stderr.decode()
    ds = PreferenceDataset.open(path)
    assert path.stat().st_size > ds._end  # a partial record really is on disk
    assert ds.num_queries == 100  # the two acknowledged appends, nothing of the torn one
    for session in (0, 1):
        np.testing.assert_array_equal(ds.session_labels(session), np.full(50, session % 2))
        np.testing.assert_array_equal(
            ds.training_arrays()[0][50 * session : 50 * (session + 1)],
            _pairs(50, offset=session).first.obs,
        )
    ds.append(
        _pairs(1), np.array([1.0]), step=3, session=2, teacher="t"
    )  # the torn tail is cut off
    ds.close()
    reopened = PreferenceDataset.open(path)
    assert reopened.num_queries == 101 and path.stat().st_size == reopened._end


# ---------------------------------------------------------------------- frames (pixel reward model)
FRAME = (1, 3, 3)


def _with_frames(pairs: SegmentPairs, seed: int) -> SegmentPairs:
    rng = np.random.default_rng(seed)

    def framed(segments: Segments) -> Segments:
        frames = rng.integers(0, 256, size=(len(segments), LENGTH, *FRAME), dtype=np.uint8)
        return Segments(segments.obs, segments.actions, segments.true_rewards, segments.start_indices, frames)

    return SegmentPairs(framed(pairs.first), framed(pairs.second))


def test_a_frame_log_keeps_the_frames_of_every_labelled_segment(tmp_path: Path) -> None:
    path = tmp_path / "preferences.log"
    ds = PreferenceDataset.create(path, OBS, ACT, LENGTH, frame_shape=FRAME)
    first, second = _with_frames(_pairs(3), 0), _with_frames(_pairs(2, offset=10), 1)
    ds.append(first, np.array([1.0, np.nan, 0.0]), step=10, session=0, teacher="oracle")
    ds.append(second, np.array([0.5, 1.0]), step=20, session=1, teacher="oracle")
    ds.close()
    reopened = PreferenceDataset.open(path)
    assert reopened.frame_shape == FRAME
    frames_1, act_1, frames_2, act_2, labels = reopened.training_arrays(frames=True)
    assert frames_1.dtype == np.uint8 and frames_1.shape == (4, LENGTH, *FRAME)  # the skipped one is left out
    np.testing.assert_array_equal(frames_1, np.concatenate([first.first.frames[[0, 2]], second.first.frames]))
    np.testing.assert_array_equal(frames_2, np.concatenate([first.second.frames[[0, 2]], second.second.frames]))
    np.testing.assert_array_equal(labels, [1.0, 0.0, 0.5, 1.0])
    # the states are kept too, and the action/label arrays match the state view
    states = reopened.training_arrays()
    np.testing.assert_array_equal(states[1], act_1)
    np.testing.assert_array_equal(states[3], act_2)
    exported = tmp_path / "labels.npz"
    reopened.export_npz(exported)
    with np.load(exported) as data:
        assert data["frames_1"].shape == (5, LENGTH, *FRAME) and tuple(data["frame_shape"]) == FRAME


def test_a_torn_frame_record_is_dropped(tmp_path: Path) -> None:
    path = tmp_path / "preferences.log"
    ds = PreferenceDataset.create(path, OBS, ACT, LENGTH, frame_shape=FRAME)
    ds.append(_with_frames(_pairs(2), 0), np.array([1.0, 0.0]), step=10, session=0, teacher="oracle")
    ds.append(_with_frames(_pairs(2, offset=5), 1), np.array([1.0, 0.0]), step=20, session=1, teacher="oracle")
    ds.close()
    with open(path, "r+b") as f:
        f.truncate(path.stat().st_size - 7)  # inside the last record's frames
    assert PreferenceDataset.open(path).num_queries == 2


def test_state_logs_stay_version_1_and_frame_logs_check_their_input(tmp_path: Path) -> None:
    state = _filled(tmp_path / "state.log")
    state.close()
    header = (tmp_path / "state.log").read_bytes()[:200]
    assert b'"version": 1' in header and b"frame_shape" not in header  # byte-compatible with older logs
    assert PreferenceDataset.open(tmp_path / "state.log").frame_shape is None
    with pytest.raises(ConfigError, match="stores no frames"):
        state.training_arrays(frames=True)

    ds = PreferenceDataset.create(tmp_path / "frames.log", OBS, ACT, LENGTH, frame_shape=FRAME)
    assert b'"version": 2' in (tmp_path / "frames.log").read_bytes()[:200]
    with pytest.raises(ConfigError, match="frames 1 must be uint8"):
        ds.append(_pairs(2), np.array([1.0, 0.0]), step=1, session=0, teacher="oracle")  # no frames
    assert ds.num_queries == 0
    # reopening with other sizes is refused, as for the state sizes
    ds.close()
    with pytest.raises(RunDirectoryError, match="frame_shape"):
        PreferenceDataset.create(tmp_path / "frames.log", OBS, ACT, LENGTH, frame_shape=(3, 3, 3))
    with pytest.raises(ConfigError, match="frame_shape"):
        PreferenceDataset.in_memory(OBS, ACT, LENGTH, frame_shape=(3, 0, 3))


# ---------------------------------------------------------------------- latest_labelled (MRN's pairs)
def _interleaved(path: Path) -> PreferenceDataset:
    """Labelled and skipped queries mixed: rows 0 1 2 | 3 4 (all skipped) | 5 6 | 7 (skipped)."""
    ds = PreferenceDataset.create(path, OBS, ACT, LENGTH)
    ds.append(_pairs(3), np.array([1.0, np.nan, 0.5]), step=1000, session=0, teacher="oracle")
    ds.append(_pairs(2, offset=5), np.array([np.nan, np.nan]), step=2000, session=1, teacher="oracle")
    ds.append(_pairs(2, offset=10), np.array([0.0, 1.0]), step=3000, session=2, teacher="oracle")
    ds.append(_pairs(1, offset=20), np.array([np.nan]), step=4000, session=3, teacher="oracle")
    return ds


def test_latest_labelled_skips_nan_and_keeps_log_order(tmp_path: Path) -> None:
    ds = _interleaved(tmp_path / "p.log")
    obs_1, act_1, obs_2, act_2, labels = ds.latest_labelled(3)
    # The skipped session and the trailing skip are not counted among the 3.
    np.testing.assert_array_equal(labels, [0.5, 0.0, 1.0])
    np.testing.assert_array_equal(obs_1[0], _pairs(3).first.obs[2])
    np.testing.assert_array_equal(obs_1[1:], _pairs(2, offset=10).first.obs)
    np.testing.assert_array_equal(act_2[1:], _pairs(2, offset=10).second.actions)
    assert obs_1.shape == (3, LENGTH, OBS) and act_1.shape == (3, LENGTH, ACT) and obs_2.dtype == np.float32
    # Each is the tail of training_arrays.
    for latest, full in zip(ds.latest_labelled(2), ds.training_arrays(), strict=True):
        np.testing.assert_array_equal(latest, full[-2:])
    # Fresh copies: writing into them leaves the log alone.
    obs_1[:] = 0
    assert ds.latest_labelled(3)[0][1].any()


def test_latest_labelled_with_fewer_than_m_returns_all_of_them(tmp_path: Path) -> None:
    ds = _interleaved(tmp_path / "p.log")
    for latest, full in zip(ds.latest_labelled(50), ds.training_arrays(), strict=True):
        np.testing.assert_array_equal(latest, full)
    assert len(ds.latest_labelled(50)[4]) == 4
    empty = PreferenceDataset.in_memory(OBS, ACT, LENGTH)
    empty.append(_pairs(2), np.array([np.nan, np.nan]), step=10, session=0, teacher="oracle")
    obs_1, _, _, act_2, labels = empty.latest_labelled(5)
    assert obs_1.shape == (0, LENGTH, OBS) and act_2.shape == (0, LENGTH, ACT) and labels.shape == (0,)


def test_latest_labelled_is_identical_after_reopening(tmp_path: Path) -> None:
    path = tmp_path / "p.log"
    written = _interleaved(path)
    written.close()
    reopened = PreferenceDataset.open(path)
    for m in (1, 3, 4, 9):
        for a, b in zip(written.latest_labelled(m), reopened.latest_labelled(m), strict=True):
            np.testing.assert_array_equal(a, b)


def test_latest_labelled_frames_and_bad_arguments(tmp_path: Path) -> None:
    ds = PreferenceDataset.create(tmp_path / "f.log", OBS, ACT, LENGTH, frame_shape=FRAME)
    ds.append(_with_frames(_pairs(3), 0), np.array([1.0, np.nan, 0.0]), step=10, session=0, teacher="oracle")
    ds.append(_with_frames(_pairs(1, offset=5), 1), np.array([np.nan]), step=20, session=1, teacher="oracle")
    frames_1, _, frames_2, _, labels = ds.latest_labelled(2, frames=True)
    assert frames_1.dtype == np.uint8 and frames_1.shape == (2, LENGTH, *FRAME)
    for latest, full in zip(ds.latest_labelled(2, frames=True), ds.training_arrays(frames=True), strict=True):
        np.testing.assert_array_equal(latest, full)
    with pytest.raises(ConfigError, match="stores no frames"):
        _interleaved(tmp_path / "p.log").latest_labelled(2, frames=True)
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ConfigError, match="m must be a positive integer"):
            ds.latest_labelled(bad)  # type: ignore[arg-type]
