"""The labelling store: queries, leases and answers in one SQLite file (``RUN/human/labels.sqlite``).

Trainer and labelling server share only this file (and the clip cache). It is what makes a
person's labels survive a crash of either process:

- WAL journal, ``synchronous=FULL``: a committed transaction is on disk when ``COMMIT`` returns;
- one transaction per answer, and the server replies only after it (:meth:`LabelStore.answer`
  returns after the commit), so an acknowledged answer is never lost;
- the choice is stored as text from a fixed set (``left``, ``right``, ``equal``, ``skip``):
  SQLite stores a float NaN as NULL, so a skip written as a NaN label would read as
  "unanswered" and be asked again;
- a query is leased to one labeller at a time (``BEGIN IMMEDIATE``: the claim is atomic across
  processes), for ``lease_s`` seconds, renewed while it is shown; ``UNIQUE(query, labeller)``
  and the redundancy count ``needed`` make a second answer impossible, and a resend with the
  same ``client_id`` is answered as the first was (idempotent).

Left and right on the page are randomised per query (``swapped``: the first segment is shown
on the right) and recorded; :func:`label_of` turns an on-screen choice into reedrl's label
(1.0 = the first segment preferred, 0.0 the second, 0.5 equal, nan skipped).

Gold queries (``human.gold_per_session``) are stored beside the session's queries with
``gold = 1`` and their true answer ``gold_label`` (1.0: the first segment has the higher true
return, else 0.0). Labellers get every open query in ``(session, rank, id)`` order, where a
query's ``rank`` is its index and a gold query's is drawn among them, so gold queries come
mixed in with the others; :meth:`LabelStore.labeller_stats` scores each labeller against them.
A store made before these columns existed gets them when it is opened (``ALTER TABLE``), its
queries ranked by their index, so old runs open, serve and resume as before.
"""

from __future__ import annotations

import io
import json
import math
import re
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from reedrl.data.segments import SegmentPairs, Segments
from reedrl.errors import ReedrlError

CHOICES = ("left", "right", "equal", "skip")
_ORDER = "q.session, COALESCE(q.rank, q.idx), q.id"
"""The order labellers get open queries in (``rank`` NULL only in rows an older reedrl wrote
into a store this one has migrated: ranked at their index, as it served them)."""
LABELLER = re.compile(r"^[A-Za-z0-9_.\-]{1,32}$")

_ADDED_QUERY_COLUMNS = (
    ("gold", "INTEGER NOT NULL DEFAULT 0 CHECK (gold IN (0, 1))"),
    ("gold_label", "REAL"),
    ("rank", "REAL"),
)
"""Columns of ``query`` added after the first stores were written: created with the table,
and added to an older store's table when it is opened (:meth:`LabelStore._migrate`)."""
_ADDED_ANSWER_COLUMNS = (
    ("wait_ms", "INTEGER"),  # how long the labeller waited for the query's clips to play
)

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS query (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    key TEXT NOT NULL UNIQUE,
    session INTEGER NOT NULL,
    idx INTEGER NOT NULL,
    step INTEGER NOT NULL,
    start_1 INTEGER NOT NULL,
    start_2 INTEGER NOT NULL,
    swapped INTEGER NOT NULL CHECK (swapped IN (0, 1)),
    needed INTEGER NOT NULL CHECK (needed >= 1),
    created REAL NOT NULL,
    closed INTEGER NOT NULL DEFAULT 0,
    segments BLOB NOT NULL,
    """ + ",\n    ".join(f"{name} {definition}" for name, definition in _ADDED_QUERY_COLUMNS) + """
);
CREATE TABLE IF NOT EXISTS lease (
    query INTEGER NOT NULL REFERENCES query(id),
    labeller TEXT NOT NULL,
    since REAL NOT NULL,
    until REAL NOT NULL,
    PRIMARY KEY (query, labeller)
);
CREATE TABLE IF NOT EXISTS answer (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    query INTEGER NOT NULL REFERENCES query(id),
    labeller TEXT NOT NULL,
    choice TEXT NOT NULL CHECK (choice IN ('left', 'right', 'equal', 'skip')),
    shown_at REAL,
    answered_at REAL NOT NULL,
    ms INTEGER,
    replays INTEGER NOT NULL DEFAULT 0,
    client_id TEXT NOT NULL UNIQUE,
    wait_ms INTEGER,
    UNIQUE (query, labeller)
);
CREATE TABLE IF NOT EXISTS event (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    at REAL NOT NULL,
    kind TEXT NOT NULL,
    query INTEGER,
    labeller TEXT,
    detail TEXT
);
"""


class StoreError(ReedrlError):
    """A request the store refuses; ``status`` is the HTTP status the server answers with."""

    status = 400


class NotFound(StoreError):
    status = 404


class Conflict(StoreError):
    status = 409


@dataclass(frozen=True)
class PostedQuery:
    """One query as the trainer posts it: its identity and both segments."""

    session: int
    index: int
    step: int
    pair: SegmentPairs
    """One pair (``len == 1``) with its segments' states, actions and true rewards."""
    physics_1: np.ndarray | None
    """``(l, P)`` float64 simulator states of the first segment's steps (for its clip)."""
    physics_2: np.ndarray | None
    swapped: bool
    gold: bool = False
    """A gold query (never used for training): its answers measure the labeller's accuracy."""
    gold_label: float | None = None
    """A gold query's true answer: 1.0 when the first segment has the higher true return, else 0.0."""
    rank: float | None = None
    """Where labellers get it within its session (ascending; None: at its ``index``)."""

    @property
    def key(self) -> str:
        """Stable across a resume: the same session, index and segments give the same key."""
        return query_key(self.session, self.index, int(self.pair.first.start_indices[0]), int(self.pair.second.start_indices[0]))


def query_key(session: int, index: int, start_1: int, start_2: int) -> str:
    return f"{session}:{index}:{start_1}:{start_2}"


@dataclass(frozen=True)
class Shown:
    """A query leased to a labeller, as the page sees it (no rewards)."""

    query_id: int
    session: int
    index: int
    """Its place (0-based) in the order the session's queries are served in: its own index in
    a session without gold queries; never a gold query's stored index, which would tell it apart."""
    session_size: int
    session_answered: int


def label_of(choice: str, swapped: bool) -> float:
    """The label of the first segment for an on-screen ``choice`` (left/right/equal/skip)."""
    if choice == "equal":
        return 0.5
    if choice == "skip":
        return math.nan
    first_on_left = not swapped
    return 1.0 if (choice == "left") == first_on_left else 0.0


def combine(labels: Sequence[float]) -> float:
    """The label of a query from its answers' labels: the mean of the non-skip ones, nan if
    every answer skipped (one answer: that answer)."""
    known = [x for x in labels if not math.isnan(x)]
    return float(np.mean(known)) if known else math.nan


def _pack(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def _unpack(blob: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


class LabelStore:
    """The SQLite labelling store at ``path`` (created with its tables when missing).

    Safe to share between threads of one process (one connection behind a lock) and between
    processes (SQLite's own locking; claims and answers are ``BEGIN IMMEDIATE`` transactions).
    """

    def __init__(self, path: Path | str, lease_s: float = 120.0) -> None:
        self.path = Path(path)
        self.lease_s = float(lease_s)
        # Every lease and event time is read from here: a test moves it instead of sleeping,
        # so lease expiry does not depend on how loaded the machine is.
        self.clock: Callable[[], float] = time.time
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute("PRAGMA foreign_keys=ON")
        with self._transaction() as db:
            for statement in filter(str.strip, _SCHEMA.split(";")):
                db.execute(statement)
            self._migrate(db)

    @staticmethod
    def _migrate(db: sqlite3.Connection) -> None:
        """Bring a store written by an older reedrl to the current schema, in the opening
        transaction (``BEGIN IMMEDIATE``: a trainer and a server opening it at once do not both
        add a column). Its queries are ranked at their index, the order they were served in."""
        present = {row[1] for row in db.execute("PRAGMA table_info(query)")}
        for name, definition in _ADDED_QUERY_COLUMNS:
            if name not in present:
                db.execute(f"ALTER TABLE query ADD COLUMN {name} {definition}")
        present = {row[1] for row in db.execute("PRAGMA table_info(answer)")}
        for name, definition in _ADDED_ANSWER_COLUMNS:
            if name not in present:
                db.execute(f"ALTER TABLE answer ADD COLUMN {name} {definition}")
        db.execute("UPDATE query SET rank = idx WHERE rank IS NULL")

    def close(self) -> None:
        with self._lock:
            self._db.close()

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        """``BEGIN IMMEDIATE`` ... ``COMMIT`` (rolled back on any error); the caller's reply
        comes after this block, hence after the commit."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _read(self, sql: str, args: tuple = ()) -> list[tuple]:
        with self._lock:
            return self._db.execute(sql, args).fetchall()

    # ------------------------------------------------------------------ metadata
    def set_meta(self, **values: Any) -> None:
        with self._transaction() as db:
            for key, value in values.items():
                db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, json.dumps(value)))

    def meta(self) -> dict[str, Any]:
        return {key: json.loads(value) for key, value in self._read("SELECT key, value FROM meta")}

    # ------------------------------------------------------------------ trainer side
    def post(self, queries: Sequence[PostedQuery], needed: int = 1) -> list[int]:
        """Store ``queries`` (those whose key exists already are kept as they are: a resumed
        trainer posting its session again asks only what is unanswered). Returns each
        query's id, in order."""
        now = self.clock()
        ids = []
        with self._transaction() as db:
            for query in queries:
                first, second = query.pair.first, query.pair.second
                arrays = {
                    "obs_1": first.obs[0], "act_1": first.actions[0], "true_rewards_1": first.true_rewards[0],
                    "obs_2": second.obs[0], "act_2": second.actions[0], "true_rewards_2": second.true_rewards[0],
                    "start_1": first.start_indices[:1], "start_2": second.start_indices[:1],
                }
                for side, physics in (("1", query.physics_1), ("2", query.physics_2)):
                    if physics is not None:
                        arrays[f"physics_{side}"] = np.asarray(physics, np.float64)
                for side, segment in (("1", first), ("2", second)):
                    if segment.frames is not None:
                        arrays[f"frames_{side}"] = segment.frames[0]
                if query.gold and query.gold_label not in (0.0, 1.0):
                    raise StoreError(f"gold query {query.key}: gold_label must be 0.0 or 1.0, got {query.gold_label!r}")
                db.execute(
                    "INSERT OR IGNORE INTO query (key, session, idx, step, start_1, start_2, swapped, needed, created, segments,"
                    " gold, gold_label, rank) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (query.key, query.session, query.index, query.step, int(first.start_indices[0]),
                     int(second.start_indices[0]), int(query.swapped), needed, now, _pack(arrays), int(query.gold),
                     float(query.gold_label) if query.gold else None,
                     float(query.index if query.rank is None else query.rank)),
                )
                ids.append(db.execute("SELECT id FROM query WHERE key = ?", (query.key,)).fetchone()[0])
            db.execute("INSERT INTO event (at, kind, detail) VALUES (?, 'post', ?)", (now, json.dumps({"ids": ids})))
        return ids

    def start_pairs(self, before_session: int) -> set[tuple[int, int]]:
        """The segments' start indices ``(start_1, start_2)`` of every query of the sessions
        before ``before_session`` (gold ones included)."""
        return {(a, b) for a, b in self._read("SELECT start_1, start_2 FROM query WHERE session < ?", (before_session,))}

    def done(self, query_ids: Sequence[int]) -> list[int]:
        """Those of ``query_ids`` with all the answers they need."""
        if not query_ids:
            return []
        marks = ",".join("?" * len(query_ids))
        rows = self._read(
            f"SELECT q.id FROM query q WHERE q.id IN ({marks}) AND"
            " (SELECT COUNT(*) FROM answer a WHERE a.query = q.id) >= q.needed",
            tuple(query_ids),
        )
        return sorted(row[0] for row in rows)

    def answered(self) -> list[int]:
        """Every query with all the answers it needs, in id order."""
        rows = self._read(
            "SELECT q.id FROM query q WHERE (SELECT COUNT(*) FROM answer a WHERE a.query = q.id) >= q.needed ORDER BY q.id"
        )
        return [row[0] for row in rows]

    def close_queries(self, query_ids: Sequence[int]) -> None:
        """The trainer has taken these answers: no more undo."""
        with self._transaction() as db:
            db.executemany("UPDATE query SET closed = 1 WHERE id = ?", [(i,) for i in query_ids])

    def reopen_all(self) -> int:
        """Offline relabelling: every query asks for one more answer (from a labeller who has
        not answered it), even once the trainer has taken it. Returns how many were reopened."""
        with self._transaction() as db:
            count = db.execute("UPDATE query SET needed = needed + 1, closed = 0").rowcount
            db.execute("INSERT INTO event (at, kind, detail) VALUES (?, 'reopen', ?)", (self.clock(), json.dumps({"queries": count})))
        return count

    def label(self, query_id: int) -> float:
        """The query's label for the first segment (see :func:`combine`)."""
        rows = self._read(
            "SELECT a.choice, q.swapped FROM answer a JOIN query q ON q.id = a.query WHERE a.query = ? ORDER BY a.id",
            (query_id,),
        )
        return combine([label_of(choice, bool(swapped)) for choice, swapped in rows])

    def pair(self, query_id: int) -> tuple[SegmentPairs, dict[str, np.ndarray]]:
        """The query's pair (states, actions, true rewards; frames when stored) and all its
        stored arrays (``physics_1``/``physics_2`` among them)."""
        arrays = self.arrays(query_id)

        def segments(side: str) -> Segments:
            return Segments(
                arrays[f"obs_{side}"][None].astype(np.float32), arrays[f"act_{side}"][None].astype(np.float32),
                arrays[f"true_rewards_{side}"][None].astype(np.float32), arrays[f"start_{side}"].astype(np.int64),
                arrays[f"frames_{side}"][None] if f"frames_{side}" in arrays else None,
            )

        return SegmentPairs(segments("1"), segments("2")), arrays

    def arrays(self, query_id: int) -> dict[str, np.ndarray]:
        rows = self._read("SELECT segments FROM query WHERE id = ?", (query_id,))
        if not rows:
            raise NotFound(f"no query {query_id}")
        return _unpack(rows[0][0])

    def query_row(self, query_id: int) -> dict[str, Any]:
        """The query's identity and state (``gold`` 0 or 1; ``gold_label`` None unless gold)."""
        names = ("id", "key", "session", "idx", "step", "start_1", "start_2", "swapped", "needed", "closed", "gold",
                 "gold_label", "rank")
        rows = self._read(f"SELECT {', '.join(names)} FROM query WHERE id = ?", (query_id,))
        if not rows:
            raise NotFound(f"no query {query_id}")
        return dict(zip(names, rows[0], strict=True))

    def answers(self, include_gold: bool = True) -> list[dict[str, Any]]:
        """Every answer with its query's identity (export, teacher fit); ``gold`` says whether
        its query is a gold one (``include_gold=False``: those left out)."""
        rows = self._read(
            "SELECT a.query, q.session, q.idx, q.swapped, a.labeller, a.choice, a.shown_at, a.answered_at, a.ms, a.replays, a.wait_ms,"
            " q.gold FROM answer a JOIN query q ON q.id = a.query" + ("" if include_gold else " WHERE q.gold = 0") + " ORDER BY a.id"
        )
        names = ("query", "session", "index", "swapped", "labeller", "choice", "shown_at", "answered_at", "ms", "replays", "wait_ms",
                 "gold")
        return [{**dict(zip(names, row, strict=True)), "gold": bool(row[-1])} for row in rows]

    # ------------------------------------------------------------------ labeller side
    def next_query(self, labeller: str, now: float | None = None) -> Shown | None:
        """Lease the labeller a query: the one it holds already (a reloaded page gets its
        lease back), else the first open query, in ``(session, rank, id)`` order (gold queries
        mixed in), that needs more answers, that it has not answered, and that is not leased to
        as many others as it still needs. None: nothing to label now."""
        _check_labeller(labeller)
        now = self.clock() if now is None else now
        with self._transaction() as db:
            db.execute("DELETE FROM lease WHERE until < ?", (now,))
            held = db.execute(
                "SELECT l.query FROM lease l WHERE l.labeller = ? AND NOT EXISTS"
                " (SELECT 1 FROM answer a WHERE a.query = l.query AND a.labeller = l.labeller) ORDER BY l.since LIMIT 1",
                (labeller,),
            ).fetchone()
            if held is not None:
                query_id = held[0]
                db.execute("UPDATE lease SET until = ? WHERE query = ? AND labeller = ?", (now + self.lease_s, query_id, labeller))
            else:
                row = db.execute(
                    "SELECT q.id FROM query q WHERE q.closed = 0"
                    " AND NOT EXISTS (SELECT 1 FROM answer a WHERE a.query = q.id AND a.labeller = ?)"
                    " AND (SELECT COUNT(*) FROM answer a WHERE a.query = q.id)"
                    "   + (SELECT COUNT(*) FROM lease l WHERE l.query = q.id AND l.labeller != ?) < q.needed"
                    f" ORDER BY {_ORDER} LIMIT 1",
                    (labeller, labeller),
                ).fetchone()
                if row is None:
                    return None
                query_id = row[0]
                db.execute(
                    "INSERT OR REPLACE INTO lease (query, labeller, since, until) VALUES (?, ?, ?, ?)",
                    (query_id, labeller, now, now + self.lease_s),
                )
            return self._shown(db, query_id)

    def peek_next(self, after: int, count: int = 1) -> list[int]:
        """The ``count`` queries likely shown after ``after`` (to render their clips ahead)."""
        rows = self._read(
            "SELECT q.id FROM query q WHERE q.closed = 0 AND q.id != ? AND NOT EXISTS"
            " (SELECT 1 FROM answer a WHERE a.query = q.id) AND NOT EXISTS (SELECT 1 FROM lease l WHERE l.query = q.id)"
            f" ORDER BY {_ORDER} LIMIT ?",
            (after, count),
        )
        return [row[0] for row in rows]

    def answer(
        self, query_id: int, labeller: str, choice: str, client_id: str, ms: int | None = None, replays: int = 0,
        now: float | None = None, wait_ms: int | None = None,
    ) -> tuple[dict[str, Any], bool]:
        """Record one answer in its own transaction; returns ``(the answer, created)``, after
        the commit. ``ms``: from both clips playing to the answer (the page's measure);
        ``wait_ms``: from the query shown to its clips playing. A resend with the same
        ``client_id`` returns the stored answer (``created`` False). Raises :class:`NotFound` for an unknown query and
        :class:`Conflict` for a second answer, an answer to a closed query, or to a query
        leased to someone else."""
        _check_labeller(labeller)
        if choice not in CHOICES:
            raise StoreError(f"choice must be one of {', '.join(CHOICES)}, got {choice!r}")
        now = self.clock() if now is None else now
        with self._transaction() as db:
            previous = db.execute(
                "SELECT query, labeller, choice FROM answer WHERE client_id = ?", (client_id,)
            ).fetchone()
            if previous is not None:
                if previous != (query_id, labeller, choice):
                    raise Conflict(f"client_id {client_id} was used for another answer")
                return {"query": query_id, "labeller": labeller, "choice": choice}, False
            row = db.execute("SELECT needed, closed FROM query WHERE id = ?", (query_id,)).fetchone()
            if row is None:
                raise NotFound(f"no query {query_id}")
            needed, closed = row
            if closed:
                raise Conflict(f"query {query_id} is closed: the trainer has taken its answers")
            if db.execute("SELECT 1 FROM answer WHERE query = ? AND labeller = ?", (query_id, labeller)).fetchone():
                raise Conflict(f"query {query_id} is already answered by {labeller}")
            count = db.execute("SELECT COUNT(*) FROM answer WHERE query = ?", (query_id,)).fetchone()[0]
            if count >= needed:
                raise Conflict(f"query {query_id} already has its {needed} answer(s)")
            db.execute("DELETE FROM lease WHERE until < ?", (now,))
            mine = db.execute("SELECT since FROM lease WHERE query = ? AND labeller = ?", (query_id, labeller)).fetchone()
            others = db.execute("SELECT COUNT(*) FROM lease WHERE query = ? AND labeller != ?", (query_id, labeller)).fetchone()[0]
            if mine is None and count + others >= needed:
                raise Conflict(f"query {query_id} is leased to another labeller")
            db.execute(
                "INSERT INTO answer (query, labeller, choice, shown_at, answered_at, ms, replays, client_id, wait_ms)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (query_id, labeller, choice, mine[0] if mine else None, now, ms, replays, client_id, wait_ms),
            )
            db.execute("DELETE FROM lease WHERE query = ? AND labeller = ?", (query_id, labeller))
        return {"query": query_id, "labeller": labeller, "choice": choice}, True

    def undo(self, labeller: str) -> int:
        """Delete the labeller's last answer while its query is open (the trainer has not
        taken it), and lease the query back to it. Returns the query id."""
        _check_labeller(labeller)
        now = self.clock()
        with self._transaction() as db:
            row = db.execute(
                "SELECT a.id, a.query, a.choice, q.closed FROM answer a JOIN query q ON q.id = a.query"
                " WHERE a.labeller = ? ORDER BY a.id DESC LIMIT 1",
                (labeller,),
            ).fetchone()
            if row is None:
                raise Conflict(f"{labeller} has no answer to undo")
            answer_id, query_id, choice, closed = row
            if closed:
                raise Conflict(f"query {query_id}'s session is closed: its answer can no longer be undone")
            db.execute("DELETE FROM answer WHERE id = ?", (answer_id,))
            db.execute("DELETE FROM lease WHERE labeller = ?", (labeller,))
            db.execute("INSERT INTO lease (query, labeller, since, until) VALUES (?, ?, ?, ?)", (query_id, labeller, now, now + self.lease_s))
            db.execute(
                "INSERT INTO event (at, kind, query, labeller, detail) VALUES (?, 'undo', ?, ?, ?)",
                (now, query_id, labeller, json.dumps({"choice": choice})),
            )
        return query_id

    def _shown(self, db: sqlite3.Connection, query_id: int) -> Shown:
        session, rank = db.execute("SELECT session, COALESCE(rank, idx) FROM query WHERE id = ?", (query_id,)).fetchone()
        # Its place in the order labellers get the session's queries, not its stored index: a
        # gold query's index (after the session's M) would give it away to the page.
        index = db.execute(
            "SELECT COUNT(*) FROM query WHERE session = ? AND (COALESCE(rank, idx) < ? OR (COALESCE(rank, idx) = ? AND id < ?))",
            (session, rank, rank, query_id),
        ).fetchone()[0]
        size = db.execute("SELECT COUNT(*) FROM query WHERE session = ?", (session,)).fetchone()[0]
        answered = db.execute(
            "SELECT COUNT(*) FROM query q WHERE q.session = ? AND (SELECT COUNT(*) FROM answer a WHERE a.query = q.id) >= q.needed",
            (session,),
        ).fetchone()[0]
        return Shown(query_id, session, index, size, answered)

    # ------------------------------------------------------------------ statistics
    def progress(self) -> dict[str, Any]:
        """The session being labelled (the oldest with a query still needing answers, else the
        newest): its size and answered count, and what is open overall. The page shows only
        this, so every labeller sees the same figures."""
        rows = self._read(
            "SELECT q.session, COUNT(*), SUM(n.answers >= q.needed), SUM(q.closed = 0 AND n.answers < q.needed)"
            " FROM query q JOIN (SELECT q2.id, (SELECT COUNT(*) FROM answer a WHERE a.query = q2.id) AS answers"
            " FROM query q2) n ON n.id = q.id GROUP BY q.session ORDER BY q.session"
        )
        if not rows:
            return {"session": None, "size": 0, "answered": 0, "open": 0}
        session, size, answered, _ = next((row for row in rows if row[3]), rows[-1])
        return {"session": session, "size": size, "answered": int(answered or 0), "open": sum(int(row[3] or 0) for row in rows)}

    def agreement(self) -> dict[str, float]:
        """Redundancy statistics over queries answered (not skipped) by two or more labellers:
        ``agreement/pairwise`` (share of agreeing labeller pairs) and ``agreement/queries``."""
        rows = self._read("SELECT a.query, a.choice, q.swapped FROM answer a JOIN query q ON q.id = a.query ORDER BY a.query")
        by_query: dict[int, list[float]] = {}
        for query, choice, swapped in rows:
            label = label_of(choice, bool(swapped))
            if not math.isnan(label):
                by_query.setdefault(query, []).append(label)
        pairs = agree = 0
        for labels in by_query.values():
            for i in range(len(labels)):
                for j in range(i + 1, len(labels)):
                    pairs += 1
                    agree += labels[i] == labels[j]
        queries = sum(len(v) > 1 for v in by_query.values())
        return {"agreement/queries": float(queries), "agreement/pairwise": agree / pairs if pairs else math.nan}

    def labeller_stats(self) -> dict[str, Any]:
        """Per-labeller quality statistics (``reedrl label RUN --stats``, the server's ``/api/stats``)::

            {"queries": int, "gold_queries": int, "labellers": [{"labeller", "answers", "skips",
             "equals", "ms_median", "ms_mean", "gold_answers", "gold_correct", "gold_accuracy",
             "gold_interval", "agreement_answers", "agreement"}, ...]}

        ``queries`` counts every stored query, gold ones included, ``gold_queries`` those; the
        labellers are sorted by name. Per labeller, over all its answers (it cannot tell gold
        queries apart): ``answers``, ``skips``, ``equals``, and the median and mean time to
        answer ``ms_*`` over the answers that recorded one (None without any).

        Gold queries: ``gold_answers`` counts every answer to one, ``gold_correct`` those that
        chose the side with the higher true return. ``gold_accuracy`` is ``gold_correct`` over
        the gold answers that chose a side: an equal or a skip is counted in ``gold_answers`` but
        is neither right nor wrong, since the person said they could not tell rather than picked
        the worse clip (so a labeller's skips show in ``skips``, not as a lower accuracy);
        ``gold_interval`` is its 95% Wilson score interval ``[low, high]``. Both None without a
        gold answer that chose a side.

        ``agreement``: over the labeller's non-skip answers to queries that at least one other
        labeller answered without skipping too (``agreement_answers`` of them; needs
        ``human.redundancy`` > 1 or ``reedrl label --relabel``), the share of (its answer, another
        labeller's answer) pairs with the same label (None without such answers).
        """
        from reedrl.reports.stats import wilson_interval

        total, gold_total = self._read("SELECT COUNT(*), COALESCE(SUM(gold), 0) FROM query")[0]
        rows = self._read(
            "SELECT a.query, a.labeller, a.choice, a.ms, q.swapped, q.gold, q.gold_label"
            " FROM answer a JOIN query q ON q.id = a.query ORDER BY a.id"
        )
        decided_by_query: dict[int, list[tuple[str, float]]] = {}
        for query, labeller, choice, _, swapped, _, _ in rows:
            label = label_of(choice, bool(swapped))
            if not math.isnan(label):
                decided_by_query.setdefault(query, []).append((labeller, label))
        labellers = []
        for name in sorted({row[1] for row in rows}):
            mine = [row for row in rows if row[1] == name]
            times = [row[3] for row in mine if row[3] is not None]
            gold = [row for row in mine if row[5]]
            sided = [row for row in gold if row[2] in ("left", "right")]
            correct = sum(label_of(choice, bool(swapped)) == gold_label for _, _, choice, _, swapped, _, gold_label in sided)
            compared = same = answers_compared = 0
            for query, _, choice, _, swapped, _, _ in mine:
                label = label_of(choice, bool(swapped))
                others = [other for who, other in decided_by_query.get(query, []) if who != name]
                if math.isnan(label) or not others:
                    continue
                answers_compared += 1
                compared += len(others)
                same += sum(other == label for other in others)
            labellers.append({
                "labeller": name,
                "answers": len(mine),
                "skips": sum(row[2] == "skip" for row in mine),
                "equals": sum(row[2] == "equal" for row in mine),
                "ms_median": float(np.median(times)) if times else None,
                "ms_mean": float(np.mean(times)) if times else None,
                "gold_answers": len(gold),
                "gold_correct": int(correct),
                "gold_accuracy": correct / len(sided) if sided else None,
                "gold_interval": list(wilson_interval(int(correct), len(sided))) if sided else None,
                "agreement_answers": answers_compared,
                "agreement": same / compared if compared else None,
            })
        return {"queries": int(total), "gold_queries": int(gold_total), "labellers": labellers}


def _check_labeller(labeller: str) -> None:
    if not isinstance(labeller, str) or not LABELLER.match(labeller):
        raise StoreError(f"labeller must match {LABELLER.pattern}, got {labeller!r}")
