"""The preference dataset D_pref, kept durably in an append-only log.

Labels may come from people (minutes each), so every :meth:`PreferenceDataset.append` is on
disk (written, flushed, ``fsync``-ed) before it returns, and a crash in the middle of an
append (SIGKILL, power loss) can only leave a torn *last* record, which :meth:`open` drops;
records written by earlier appends are never rewritten.

File format (little-endian), ``reedrl-preference-log`` version 1 (states only) or 2 (with
frames)::

    header  : b"REEDRLPF" | uint32 json_length | uint32 crc32(json) | json
              json = {"format", "version", "obs_dim", "act_dim", "segment_length"}
                     + (version 2) "frame_shape": [C, H, W]
    record* : b"PREC" | uint64 payload_length | uint32 crc32(tag + length + payload) | payload
    payload : uint32 n | int64 step | int64 session | int64 first_query_index
              | uint16 teacher_length | teacher (utf-8)
              | obs_1 f4 (n, l, obs_dim) | act_1 f4 (n, l, act_dim) | true_rewards_1 f4 (n, l)
              | start_indices_1 i8 (n,) | the same four for the second segments | labels f4 (n,)
              | (version 2) frames_1 u1 (n, l, C, H, W) | frames_2 u1 (n, l, C, H, W)

One record holds one ``append`` call (a batch of queries), so an append is all-or-nothing.
A log without frames is written as version 1, byte for byte as before frames existed; a
pixel reward model's log (version 2) also keeps the frames its segments were shown as, since
the labels were given on them (the paid-for data: a frame store is overwritten as its ring
wraps). Both versions open.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from reedrl.data.segments import SegmentPairs, Segments
from reedrl.errors import ConfigError, RunDirectoryError

try:  # advisory lock so two processes never append to one log; not available on Windows
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

MAGIC = b"REEDRLPF"
FORMAT = "reedrl-preference-log"
VERSION = 1
"""The version of a log without frames."""
FRAMES_VERSION = 2
"""The version of a log that also stores each segment's frames."""
_HEADER = struct.Struct("<8sII")  # magic, json length, crc32 of the json
_RECORD = struct.Struct("<4sQI")  # tag, payload length, crc32 of tag + length + payload
_TAG = b"PREC"
_META = struct.Struct("<IqqqH")  # n, step, session, first query index, teacher name length


class _Column:
    """A numpy array that grows by doubling (amortised O(1) per appended row)."""

    def __init__(self, tail: tuple[int, ...], dtype: np.dtype | type) -> None:
        self._data = np.empty((0, *tail), dtype=dtype)
        self._size = 0

    def extend(self, block: np.ndarray) -> None:
        need = self._size + len(block)
        if need > len(self._data):
            grown = np.empty(
                (max(need, 2 * len(self._data), 16), *self._data.shape[1:]), self._data.dtype
            )
            grown[: self._size] = self._data[: self._size]
            self._data = grown
        self._data[self._size : need] = block
        self._size = need

    @property
    def values(self) -> np.ndarray:
        """The filled rows (a view: copy before handing it out for writing)."""
        return self._data[: self._size]


class PreferenceDataset:
    """Labelled (and skipped) queries: both segments, label, env step, session, query index, teacher.

    Labels: 1.0 first preferred, 0.0 second preferred, 0.5 equal, nan = skipped (stored so the
    query is never asked again; excluded from :meth:`training_arrays`).
    With ``frame_shape`` ``(C, H, W)`` every appended segment must carry its uint8 frames,
    which are stored beside its states.
    Build with :meth:`create`, :meth:`open` or :meth:`in_memory`.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        segment_length: int,
        path: Path | None = None,
        frame_shape: tuple[int, ...] | None = None,
    ) -> None:
        for name, value in (
            ("obs_dim", obs_dim),
            ("act_dim", act_dim),
            ("segment_length", segment_length),
        ):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ConfigError(f"{name}: must be a positive integer, got {value!r}")
        self.obs_dim, self.act_dim, self.segment_length = (
            int(obs_dim),
            int(act_dim),
            int(segment_length),
        )
        if frame_shape is not None:
            frame_shape = tuple(frame_shape)
            if len(frame_shape) != 3 or not all(
                isinstance(d, (int, np.integer)) and not isinstance(d, bool) and d >= 1 for d in frame_shape
            ):
                raise ConfigError(f"frame_shape: must be three positive integers (C, H, W), got {frame_shape!r}")
            frame_shape = tuple(int(d) for d in frame_shape)
        self.frame_shape: tuple[int, ...] | None = frame_shape
        self.path = path
        length = self.segment_length
        self._columns: dict[str, _Column] = {}
        for suffix in ("1", "2"):
            self._columns[f"obs_{suffix}"] = _Column((length, self.obs_dim), np.float32)
            self._columns[f"act_{suffix}"] = _Column((length, self.act_dim), np.float32)
            self._columns[f"true_rewards_{suffix}"] = _Column((length,), np.float32)
            self._columns[f"start_indices_{suffix}"] = _Column((), np.int64)
            if frame_shape is not None:
                self._columns[f"frames_{suffix}"] = _Column((length, *frame_shape), np.uint8)
        for name, dtype in (
            ("labels", np.float32),
            ("steps", np.int64),
            ("sessions", np.int64),
            ("query_indices", np.int64),
            ("teacher_ids", np.int32),
        ):
            self._columns[name] = _Column((), dtype)
        self._teachers: list[str] = []
        self._session_counts: dict[int, int] = {}
        self._num_labelled = 0
        self._end = 0  # byte offset just past the last valid record
        self._file: io.BufferedRandom | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def in_memory(
        cls, obs_dim: int, act_dim: int, segment_length: int, frame_shape: tuple[int, ...] | None = None
    ) -> PreferenceDataset:
        """A dataset that never touches the disk (tests, tools)."""
        return cls(obs_dim, act_dim, segment_length, frame_shape=frame_shape)

    @classmethod
    def create(
        cls,
        path: Path | str,
        obs_dim: int,
        act_dim: int,
        segment_length: int,
        frame_shape: tuple[int, ...] | None = None,
    ) -> PreferenceDataset:
        """Start a new log at ``path``; raises :class:`RunDirectoryError` if it already holds queries.

        An existing log with matching sizes and no queries is reused (a run that crashed
        before its first feedback session). ``frame_shape`` makes a version-2 log that also
        stores every segment's frames.
        """
        path = Path(path)
        dataset = cls(obs_dim, act_dim, segment_length, path, frame_shape)
        if path.exists():
            existing = cls.open(path)
            if existing.num_queries > 0:
                raise RunDirectoryError(
                    f"{path} already holds {existing.num_queries} preference queries; open it to resume "
                    "or choose a new run directory"
                )
            existing._check_sizes(dataset.obs_dim, dataset.act_dim, dataset.segment_length, dataset.frame_shape)
            return existing
        fields: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "obs_dim": dataset.obs_dim,
            "act_dim": dataset.act_dim,
            "segment_length": dataset.segment_length,
        }
        if dataset.frame_shape is not None:
            fields.update(version=FRAMES_VERSION, frame_shape=list(dataset.frame_shape))
        header = json.dumps(fields, sort_keys=True).encode()
        path.parent.mkdir(parents=True, exist_ok=True)
        # Header written to a temporary name and renamed: the log either exists whole or not at all.
        temporary = path.with_name(path.name + ".tmp")
        with open(temporary, "wb") as f:
            f.write(_HEADER.pack(MAGIC, len(header), zlib.crc32(header)) + header)
            f.flush()
            os.fsync(f.fileno())
        os.replace(temporary, path)
        _fsync_directory(path.parent)
        dataset._end = _HEADER.size + len(header)
        return dataset

    @classmethod
    def open(cls, path: Path | str) -> PreferenceDataset:
        """Load an existing log (to resume). A torn last record is dropped (and cut off at the
        next append); a foreign or corrupt file raises :class:`RunDirectoryError`."""
        path = Path(path)
        if not path.is_file():
            raise RunDirectoryError(f"no preference log at {path}")
        with open(path, "rb") as f:
            info = _read_header(f, path)
            dataset = cls(info["obs_dim"], info["act_dim"], info["segment_length"], path, info["frame_shape"])
            dataset._end = f.tell()
            size = os.fstat(f.fileno()).st_size
            while dataset._end < size:
                payload = _read_record(f, dataset._end, size, path)
                if payload is None:  # torn tail: the append that wrote it never returned
                    break
                dataset._add(*dataset._parse(payload, path))
                dataset._end = f.tell()
        return dataset

    # ------------------------------------------------------------------ writing
    def append(
        self, pairs: SegmentPairs, labels: np.ndarray, step: int, session: int, teacher: str
    ) -> None:
        """Store ``N`` queries with their labels ``(N,)``; durable on disk when this returns.

        Query indices within ``session`` continue from those already stored for it.
        """
        block = self._validated(pairs, labels, step, session, teacher)
        count = len(labels)
        if count == 0:
            return
        first_index = self._session_counts.get(int(session), 0)
        meta = (count, int(step), int(session), first_index, teacher)
        if self.path is not None:
            self._write_record(meta, block)
        self._add(meta, block)

    def close(self) -> None:
        """Release the file handle and its lock (appending reopens it)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> PreferenceDataset:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ reading
    @property
    def num_queries(self) -> int:
        """Stored queries, skipped ones included."""
        return len(self._columns["labels"].values)

    @property
    def num_labelled(self) -> int:
        """Stored queries with a label (not skipped): the training set size."""
        return self._num_labelled

    def __len__(self) -> int:
        return self._num_labelled

    @property
    def labels(self) -> np.ndarray:
        """Every stored label ``(num_queries,)`` float32, nan for skipped queries (a copy)."""
        return self._columns["labels"].values.copy()

    @property
    def session_ids(self) -> list[int]:
        """The sessions that have stored queries, ascending."""
        return [int(i) for i in np.unique(self._columns["sessions"].values)]

    def session_labels(self, session: int) -> np.ndarray:
        """Labels stored for ``session`` ``(n,)`` float32 in query-index order (nan = skipped)."""
        sessions = self._columns["sessions"].values
        where = np.flatnonzero(sessions == session)
        order = np.argsort(self._columns["query_indices"].values[where], kind="stable")
        return self._columns["labels"].values[where[order]].copy()

    def session_queries(self, session: int) -> tuple[SegmentPairs, np.ndarray]:
        """``(pairs, query_indices)`` of every query stored for ``session``, skipped ones
        included, in query-index order (copies; frames when the log stores them)."""
        where = np.flatnonzero(self._columns["sessions"].values == session)
        where = where[np.argsort(self._columns["query_indices"].values[where], kind="stable")]

        def segments(side: str) -> Segments:
            frames = self._columns[f"frames_{side}"].values[where] if self.frame_shape is not None else None
            return Segments(
                self._columns[f"obs_{side}"].values[where], self._columns[f"act_{side}"].values[where],
                self._columns[f"true_rewards_{side}"].values[where], self._columns[f"start_indices_{side}"].values[where],
                frames,
            )

        return SegmentPairs(segments("1"), segments("2")), self._columns["query_indices"].values[where].copy()

    def start_index_pairs(self) -> np.ndarray:
        """``(num_queries, 2)`` int64 buffer start indices of every stored query's two segments."""
        return np.stack([self._columns["start_indices_1"].values, self._columns["start_indices_2"].values], axis=1)

    def training_arrays(
        self, frames: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(obs_1, act_1, obs_2, act_2, labels)`` of the labelled queries only: ``(P, l, d)``
        float32 segments and ``(P,)`` float32 labels (fresh copies).

        ``frames=True``: each segment's uint8 frames ``(P, l, C, H, W)`` in place of its states
        (what a pixel reward model trains on); the log must store frames."""
        if frames and self.frame_shape is None:
            raise ConfigError("training_arrays(frames=True): this preference log stores no frames")
        labelled = ~np.isnan(self._columns["labels"].values)
        names = ("frames_1", "act_1", "frames_2", "act_2", "labels") if frames else ("obs_1", "act_1", "obs_2", "act_2", "labels")
        obs_1, act_1, obs_2, act_2, labels = (
            self._columns[name].values[labelled] for name in names
        )
        return obs_1, act_1, obs_2, act_2, labels

    def latest_labelled(
        self, m: int, frames: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The ``m`` most recently stored labelled queries, as :meth:`training_arrays` returns
        them (``(P, l, d)`` float32 segments, ``(P,)`` labels, fresh copies), ``P = min(m,
        num_labelled)``, in log order: the oldest of the ``m`` first.

        MRN's outer loss reads its pairs this way (``idxs = arange(index - M, index)`` over the
        label ring, BASELINES.md section 2, item 5). Skipped (nan) queries are never counted
        among the ``m`` (MRN stores only labelled pairs too), and with fewer than ``m`` labelled
        queries stored all of them are returned instead of MRN's uninitialised rows. After a
        session with skips the ``m`` reach back into earlier sessions, as in MRN: BASELINES.md
        lists that mixing as a fault, but issue 12 specifies "the m most recent labelled pairs",
        so it is kept (restricting the pairs to the latest session would be the alternative).
        ``frames=True`` as in :meth:`training_arrays`.
        """
        if not isinstance(m, (int, np.integer)) or isinstance(m, bool) or m < 1:
            raise ConfigError(f"latest_labelled: m must be a positive integer, got {m!r}")
        if frames and self.frame_shape is None:
            raise ConfigError("latest_labelled(frames=True): this preference log stores no frames")
        # Row order is append order, both live and after open() replays the records, so the
        # last m labelled rows are the m most recent labelled queries.
        rows = np.flatnonzero(~np.isnan(self._columns["labels"].values))[-int(m) :]
        names = ("frames_1", "act_1", "frames_2", "act_2", "labels") if frames else ("obs_1", "act_1", "obs_2", "act_2", "labels")
        obs_1, act_1, obs_2, act_2, labels = (self._columns[name].values[rows] for name in names)
        return obs_1, act_1, obs_2, act_2, labels

    def export_npz(self, path: Path | str, extra: dict[str, np.ndarray] | None = None) -> None:
        """Write every stored query (skipped included) to one ``.npz`` file, atomically.

        Keys: obs_1, act_1, true_rewards_1, start_indices_1, the same with _2, labels, steps,
        sessions, query_indices, teachers (str per query), and obs_dim, act_dim, segment_length;
        a log with frames adds frames_1, frames_2 (uint8 ``(n, l, C, H, W)``) and frame_shape.
        ``extra``: more per-query columns ``(num_queries, ...)`` (a human run's labellers and
        timings, :func:`reedrl.human.export.answer_columns`).
        """
        write_npz(path, self.export_arrays(extra))

    def export_arrays(self, extra: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
        """The arrays :meth:`export_npz` writes (to merge exports before writing them)."""
        arrays: dict[str, Any] = {
            name: column.values for name, column in self._columns.items() if name != "teacher_ids"
        }
        names = np.array(self._teachers if self._teachers else [""], dtype=str)
        arrays["teachers"] = names[self._columns["teacher_ids"].values]
        arrays.update(
            obs_dim=self.obs_dim, act_dim=self.act_dim, segment_length=self.segment_length
        )
        if self.frame_shape is not None:
            arrays["frame_shape"] = np.asarray(self.frame_shape, dtype=np.int64)
        for name, column in (extra or {}).items():
            if name in arrays or len(column) != self.num_queries:
                raise ConfigError(f"export_npz: extra column {name!r} clashes or has {len(column)} rows, not {self.num_queries}")
            arrays[name] = column
        return arrays

    # ------------------------------------------------------------------ internals
    def _check_sizes(
        self, obs_dim: int, act_dim: int, segment_length: int, frame_shape: tuple[int, ...] | None
    ) -> None:
        mine, theirs = (
            (self.obs_dim, self.act_dim, self.segment_length, self.frame_shape),
            (obs_dim, act_dim, segment_length, frame_shape),
        )
        if mine != theirs:
            raise RunDirectoryError(
                f"{self.path} holds (obs_dim, act_dim, segment_length, frame_shape) = {mine}, "
                f"but {theirs} was requested"
            )

    def _validated(
        self, pairs: SegmentPairs, labels: np.ndarray, step: int, session: int, teacher: str
    ) -> dict[str, np.ndarray]:
        count = len(pairs)
        labels = np.asarray(labels)
        if labels.shape != (count,):
            raise ConfigError(
                f"labels: expected shape ({count},) for {count} pairs, got {labels.shape}"
            )
        labels = labels.astype(np.float32)
        known = labels[~np.isnan(labels)]
        if ((known < 0) | (known > 1)).any():
            raise ConfigError(
                "labels: must be nan (skipped) or lie in [0, 1] (1 first preferred, 0 second, 0.5 equal)"
            )
        for name, value in (("step", step), ("session", session)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 0:
                raise ConfigError(f"{name}: must be a non-negative integer, got {value!r}")
        if not isinstance(teacher, str) or not teacher or len(teacher.encode()) > 0xFFFF:
            raise ConfigError(f"teacher: must be a non-empty name, got {teacher!r}")
        length = self.segment_length
        block: dict[str, np.ndarray] = {}
        for suffix, segments in (("1", pairs.first), ("2", pairs.second)):
            expected = {
                "obs": (count, length, self.obs_dim),
                "actions": (count, length, self.act_dim),
                "true_rewards": (count, length),
            }
            for field, shape in expected.items():
                if getattr(segments, field).shape != shape:
                    raise ConfigError(
                        f"pairs: segment {field} {suffix} has shape {getattr(segments, field).shape}, expected {shape}"
                    )
            block[f"obs_{suffix}"] = np.ascontiguousarray(segments.obs, dtype="<f4")
            block[f"act_{suffix}"] = np.ascontiguousarray(segments.actions, dtype="<f4")
            block[f"true_rewards_{suffix}"] = np.ascontiguousarray(
                segments.true_rewards, dtype="<f4"
            )
            block[f"start_indices_{suffix}"] = np.ascontiguousarray(
                segments.start_indices, dtype="<i8"
            )
            if self.frame_shape is not None:
                expected_frames = (count, length, *self.frame_shape)
                frames = segments.frames
                if frames is None or frames.shape != expected_frames or frames.dtype != np.uint8:
                    got = "none" if frames is None else f"{frames.dtype} {frames.shape}"
                    raise ConfigError(
                        f"pairs: segment frames {suffix} must be uint8 {expected_frames} (this log stores frames), got {got}"
                    )
                block[f"frames_{suffix}"] = np.ascontiguousarray(frames)
        block["labels"] = np.ascontiguousarray(labels, dtype="<f4")
        return block

    def _record_parts(
        self, meta: tuple[int, int, int, int, str], block: dict[str, np.ndarray]
    ) -> list[bytes | memoryview]:
        count, step, session, first_index, teacher = meta
        name = teacher.encode()
        parts: list[bytes | memoryview] = [
            _META.pack(count, step, session, first_index, len(name)),
            name,
        ]
        parts += [memoryview(block[key]).cast("B") for key in self._payload_order]
        return parts

    def _write_record(
        self, meta: tuple[int, int, int, int, str], block: dict[str, np.ndarray]
    ) -> None:
        assert self.path is not None
        parts = self._record_parts(meta, block)
        length = sum(len(part) for part in parts)
        head = _TAG + struct.pack("<Q", length)
        crc = zlib.crc32(head)
        for part in parts:
            crc = zlib.crc32(part, crc)
        f = self._writer()
        try:
            f.seek(self._end)
            f.write(_RECORD.pack(_TAG, length, crc))
            for part in parts:
                f.write(part)
            f.flush()
            os.fsync(f.fileno())
        except BaseException:
            # Never leave a partial record behind a later one: cut back to the last good record.
            with contextlib.suppress(OSError):
                f.truncate(self._end)
                f.flush()
                os.fsync(f.fileno())
            raise
        self._end += _RECORD.size + length

    def _writer(self) -> io.BufferedRandom:
        if self._file is None:
            assert self.path is not None
            f = open(self.path, "r+b")  # kept open across appends; close() releases it
            if fcntl is not None:
                try:
                    fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    f.close()
                    raise RunDirectoryError(
                        f"{self.path} is being written by another process"
                    ) from None
            try:
                self._cut_torn_tail(f)
            except BaseException:
                f.close()
                raise
            self._file = f
        return self._file

    def _cut_torn_tail(self, f: io.BufferedRandom) -> None:
        """Truncate a torn record left by a crashed append; refuse if the file changed otherwise."""
        assert self.path is not None
        size = os.fstat(f.fileno()).st_size
        if size == self._end:
            return
        if size > self._end:
            f.seek(self._end)
            if _read_record(f, self._end, size, self.path) is None:
                f.truncate(self._end)
                f.flush()
                os.fsync(f.fileno())
                return
        raise RunDirectoryError(f"{self.path} changed on disk since it was opened; open it again")

    def _parse(
        self, payload: bytes, path: Path
    ) -> tuple[tuple[int, int, int, int, str], dict[str, np.ndarray]]:
        try:
            count, step, session, first_index, name_length = _META.unpack_from(payload, 0)
            offset = _META.size
            teacher = payload[offset : offset + name_length].decode()
            offset += name_length
            block: dict[str, np.ndarray] = {}
            for key in self._payload_order:
                dtype, tail = self._layout(key)
                shape = (count, *tail)
                size = int(np.prod(shape)) * np.dtype(dtype).itemsize
                if offset + size > len(payload):
                    raise ValueError("payload too short")
                block[key] = np.frombuffer(
                    payload, dtype=dtype, count=int(np.prod(shape)), offset=offset
                ).reshape(shape)
                offset += size
            if offset != len(payload):
                raise ValueError("payload too long")
        except (struct.error, ValueError, UnicodeDecodeError) as error:
            raise RunDirectoryError(f"{path}: malformed preference record ({error})") from None
        return (count, step, session, first_index, teacher), block

    @property
    def _payload_order(self) -> tuple[str, ...]:
        return _PAYLOAD_ORDER + (_FRAME_PAYLOAD if self.frame_shape is not None else ())

    def _layout(self, key: str) -> tuple[str, tuple[int, ...]]:
        length = self.segment_length
        if key.startswith("frames_"):
            assert self.frame_shape is not None
            return "u1", (length, *self.frame_shape)
        if key.startswith("obs_"):
            return "<f4", (length, self.obs_dim)
        if key.startswith("act_"):
            return "<f4", (length, self.act_dim)
        if key.startswith("true_rewards_"):
            return "<f4", (length,)
        if key.startswith("start_indices_"):
            return "<i8", ()
        return "<f4", ()  # labels

    def _add(self, meta: tuple[int, int, int, int, str], block: dict[str, np.ndarray]) -> None:
        count, step, session, first_index, teacher = meta
        for key, values in block.items():
            self._columns[key].extend(values)
        if teacher not in self._teachers:
            self._teachers.append(teacher)
        self._columns["teacher_ids"].extend(np.full(count, self._teachers.index(teacher), np.int32))
        self._columns["steps"].extend(np.full(count, step, np.int64))
        self._columns["sessions"].extend(np.full(count, session, np.int64))
        self._columns["query_indices"].extend(
            np.arange(first_index, first_index + count, dtype=np.int64)
        )
        self._session_counts[session] = max(
            self._session_counts.get(session, 0), first_index + count
        )
        self._num_labelled += int(np.count_nonzero(~np.isnan(block["labels"])))


_PAYLOAD_ORDER = (
    "obs_1",
    "act_1",
    "true_rewards_1",
    "start_indices_1",
    "obs_2",
    "act_2",
    "true_rewards_2",
    "start_indices_2",
    "labels",
)
_FRAME_PAYLOAD = ("frames_1", "frames_2")  # version 2 only, after the version-1 fields


EXPORT_META_KEYS = ("obs_dim", "act_dim", "segment_length", "frame_shape")
"""The keys of an export that describe the whole file; every other key is a per-query column."""


def write_npz(path: Path | str, arrays: dict[str, Any]) -> None:
    """``np.savez`` of ``arrays`` to ``path``, atomically (a temporary file, fsynced, renamed)."""
    path = Path(path)
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(temporary, path)


def _read_header(f: io.BufferedReader, path: Path) -> dict[str, Any]:
    raw = f.read(_HEADER.size)
    if len(raw) < _HEADER.size or raw[: len(MAGIC)] != MAGIC:
        raise RunDirectoryError(
            f"{path} is not a reedrl preference log (missing {MAGIC.decode()} header)"
        )
    _, length, crc = _HEADER.unpack(raw)
    body = f.read(length)
    if len(body) != length or zlib.crc32(body) != crc:
        raise RunDirectoryError(f"{path}: the preference log header is corrupt")
    try:
        info = json.loads(body)
    except ValueError:
        raise RunDirectoryError(f"{path}: the preference log header is not valid JSON") from None
    if info.get("format") != FORMAT:
        raise RunDirectoryError(
            f"{path} is not a reedrl preference log (format {info.get('format')!r})"
        )
    if info.get("version") not in (VERSION, FRAMES_VERSION):
        raise RunDirectoryError(
            f"{path}: preference log version {info.get('version')!r}; this reedrl reads {VERSION} and {FRAMES_VERSION}"
        )
    try:
        sizes: dict[str, Any] = {key: int(info[key]) for key in ("obs_dim", "act_dim", "segment_length")}
    except (KeyError, TypeError, ValueError):
        raise RunDirectoryError(
            f"{path}: the preference log header lacks the segment sizes"
        ) from None
    sizes["frame_shape"] = None
    if info["version"] == FRAMES_VERSION:
        shape = info.get("frame_shape")
        if not isinstance(shape, list) or len(shape) != 3 or not all(isinstance(d, int) and d > 0 for d in shape):
            raise RunDirectoryError(f"{path}: a version-2 preference log header needs frame_shape [C, H, W]")
        sizes["frame_shape"] = tuple(shape)
    return sizes


def _read_record(f: io.BufferedReader, offset: int, size: int, path: Path) -> bytes | None:
    """The payload of the record at ``offset``, or None when the rest of the file is a torn record.

    A crash mid-append leaves a prefix of the record (SIGKILL) or, after power loss, possibly
    zeros; anything else that fails its checks before the end of the file is corruption.
    """
    head = f.read(_RECORD.size)
    if len(head) < _RECORD.size:
        return None
    tag, length, crc = _RECORD.unpack(head)
    end = offset + _RECORD.size + length
    if tag != _TAG:
        if _rest_is_zero(f, offset):
            return None
        raise RunDirectoryError(f"{path}: corrupt preference record at byte {offset} (bad tag)")
    if end > size:
        return None
    payload = f.read(length)
    if zlib.crc32(payload, zlib.crc32(head[:12])) != crc:
        if end == size:  # the last record: an incomplete write that did not change the length
            return None
        raise RunDirectoryError(
            f"{path}: corrupt preference record at byte {offset} (checksum mismatch)"
        )
    return payload


def _rest_is_zero(f: io.BufferedReader, offset: int) -> bool:
    f.seek(offset)
    while chunk := f.read(1 << 20):
        if chunk.count(0) != len(chunk):
            return False
    return True


def _fsync_directory(directory: Path) -> None:
    """Make a rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)
