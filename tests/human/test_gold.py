"""Quality control (issue 30): gold queries mixed into the sessions, never trained on, and each
labeller's statistics (answers, time per label, gold accuracy with its Wilson interval,
agreement with the others), down to a scripted labeller with a known mistake rate."""

from __future__ import annotations

import json
import math
import os
import signal
import sqlite3
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")

from reedrl.data.preferences import PreferenceDataset  # noqa: E402
from reedrl.errors import ConfigError  # noqa: E402
from reedrl.human.config import HumanConfig  # noqa: E402
from reedrl.human.store import LabelStore, PostedQuery, _pack  # noqa: E402
from reedrl.human.teacher import HumanTeacher  # noqa: E402
from reedrl.reports.stats import wilson_interval  # noqa: E402
from reedrl.teachers.base import QueryContext  # noqa: E402
from tests.human.helpers import (  # noqa: E402
    make_store,
    oracle_choice,
    start_train,
    toy_pair,
    wait_for_store,
    wait_healthy,
)
from tests.human.test_teacher import LENGTH, queries, toy_buffer  # noqa: E402


# ---------------------------------------------------------------------------------- settings
def test_gold_per_session_is_an_integer_from_0_to_20(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert HumanConfig().gold_per_session == 0  # off by default
    assert HumanConfig(gold_per_session=20).gold_per_session == 20
    for bad in (-1, 21, 2.5, True, "3"):
        with pytest.raises(ConfigError, match=r"human\.gold_per_session"):
            HumanConfig(gold_per_session=bad)
    from reedrl.interfaces.cli import main

    assert main(["train", "toy/point-reach", "--teacher", "human", "--set", "human.gold_per_session=21",
                 "--out", str(tmp_path / "runs")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "human.gold_per_session" in lines[0] and not (tmp_path / "runs").exists()


def test_wilson_interval_matches_published_values() -> None:
    # Wilson (1927) score interval, 95%: the textbook values (Newcombe 1998, table I).
    assert wilson_interval(7, 10) == pytest.approx((0.3968, 0.8922), abs=1e-4)
    assert wilson_interval(2, 3) == pytest.approx((0.2077, 0.9385), abs=1e-4)
    assert wilson_interval(0, 10) == (0.0, pytest.approx(0.2775, abs=1e-4))  # never below 0, unlike Wald's
    assert wilson_interval(10, 10) == (pytest.approx(0.7225, abs=1e-4), 1.0)
    low, high = wilson_interval(75, 100, confidence=0.9)
    assert low < 0.75 < high and high - low < wilson_interval(75, 100)[1] - wilson_interval(75, 100)[0]
    for successes, trials in ((0, 0), (4, 3), (-1, 3)):
        with pytest.raises(ConfigError):
            wilson_interval(successes, trials)


# ---------------------------------------------------------------------------------- the teacher
def answer_in_order(human: HumanTeacher, served: list[tuple[int, int]], choice: str = "left") -> None:
    """Answer every query as it is served, noting (query id, the index the page was shown)."""
    while (shown := human.store.next_query("tester")) is not None:
        served.append((shown.query_id, shown.index))
        human.store.answer(shown.query_id, "tester", choice, f"client-{shown.query_id}")


def test_gold_queries_are_mixed_in_waited_for_and_never_trained_on(tmp_path: Path) -> None:
    buffer, log = toy_buffer(), PreferenceDataset.in_memory(2, 2, LENGTH)
    config = HumanConfig(gold_per_session=2, progress_every=0.2)
    human = HumanTeacher(config, tmp_path, "toy/point-reach", LENGTH, seed=0, log=lambda m: None, start_server=False)
    asked = queries(buffer, 4, seed=1)
    served: list[tuple[int, int]] = []
    threading.Timer(0.3, answer_in_order, args=(human, served)).start()
    got, labels = human.label_queries(asked, QueryContext(0, 0, buffer, log))

    # The session waited for all six (gold ones included) and returned only its four queries.
    rows = [human.store.query_row(i) for i in range(1, 7)]
    gold = [row for row in rows if row["gold"]]
    assert len(served) == 6 and len(got) == 4 and len(labels) == 4
    np.testing.assert_array_equal(got.first.start_indices, asked.first.start_indices)
    assert sorted(row["idx"] for row in gold) == [4, 5]  # indices after the session's M: distinct keys
    assert all(row["closed"] for row in rows)  # gold ones closed too: no undo, never asked again
    # Mixed in: served (and numbered: ids interleave) by rank, a gold query's drawn among the M.
    order = [query_id for query_id, _ in served]
    assert order == sorted(order) and [row["id"] for row in gold] != [5, 6]
    assert [index for _, index in served] == list(range(6))  # the page sees places, never index 4 or 5
    assert all(0 <= row["rank"] < 4 for row in gold)
    # Gold pairs differ clearly in true return; their label says which segment is better.
    for row in gold:
        arrays = human.store.arrays(row["id"])
        gap = float(arrays["true_rewards_1"].astype(np.float64).sum() - arrays["true_rewards_2"].astype(np.float64).sum())
        assert gap != 0 and row["gold_label"] == (1.0 if gap > 0 else 0.0)
        assert arrays["physics_1"].shape == (LENGTH, 2)  # rendered like any query
    gaps = [abs(float(human.store.arrays(i)["true_rewards_1"].sum() - human.store.arrays(i)["true_rewards_2"].sum()))
            for i in range(1, 7)]
    real_gaps = [gap for gap, row in zip(gaps, rows, strict=True) if not row["gold"]]
    assert min(gap for gap, row in zip(gaps, rows, strict=True) if row["gold"]) > np.median(real_gaps)

    # The log holds the four; a resumed session posts the same gold pairs (same keys) and
    # returns nothing more.
    log.append(got, labels, step=0, session=0, teacher="human")
    again = HumanTeacher(config, tmp_path, "toy/point-reach", LENGTH, seed=0, log=lambda m: None, start_server=False)
    got_again, _ = again.label_queries(asked, QueryContext(0, 0, buffer, log))
    assert len(got_again) == 0 and len(again.store._read("SELECT id FROM query")) == 6
    # Another session draws other gold pairs.
    threading.Timer(0.3, answer_in_order, args=(again, served)).start()
    got_next, _ = again.label_queries(queries(buffer, 4, seed=2), QueryContext(1, 100, buffer, log))
    assert len(got_next) == 4
    rows = [again.store.query_row(i) for (i,) in again.store._read("SELECT id FROM query")]
    assert len(rows) == 12 and [row["session"] for row in rows if row["gold"]] == [0, 0, 1, 1]
    starts = [{(row["start_1"], row["start_2"]) for row in rows if row["gold"] and row["session"] == s} for s in (0, 1)]
    assert starts[0] != starts[1]


def test_without_gold_queries_nothing_changes(tmp_path: Path) -> None:
    buffer, log = toy_buffer(), PreferenceDataset.in_memory(2, 2, LENGTH)
    human = HumanTeacher(HumanConfig(progress_every=0.2), tmp_path, "toy/point-reach", LENGTH, seed=0,
                         log=lambda m: None, start_server=False)
    served: list[tuple[int, int]] = []
    threading.Timer(0.2, answer_in_order, args=(human, served)).start()
    got, _ = human.label_queries(queries(buffer, 3, seed=1), QueryContext(0, 0, buffer, log))
    assert len(got) == 3 and served == [(1, 0), (2, 1), (3, 2)]
    assert [human.store.query_row(i)["rank"] for i in (1, 2, 3)] == [0.0, 1.0, 2.0]


# ---------------------------------------------------------------------------------- hand-built stores
def post_gold(store: LabelStore, labels: list[float], session: int = 0, first_index: int = 4, needed: int = 1) -> list[int]:
    """Gold queries ``first_index``.. of ``session`` (toy pairs; ``labels`` given, not measured)."""
    rng = np.random.default_rng(77)
    posted = []
    for j, label in enumerate(labels):
        pair, p1, p2 = toy_pair(rng, 5000 + 2 * j, 5001 + 2 * j)
        posted.append(PostedQuery(session, first_index + j, 0, pair, p1, p2, swapped=bool(j % 2), gold=True,
                                  gold_label=label, rank=first_index - 0.5 - j))
    return store.post(posted, needed=needed)


def stats_store(run_dir: Path) -> LabelStore:
    """Queries 1-4 (swapped on 2 and 4) and gold queries 5-7 (labels 1, 0, 1; swapped on 6),
    answered by alice, bob and carol as the expected numbers of the tests below say."""
    store = make_store(run_dir, queries=4, needed=3)
    assert post_gold(store, [1.0, 0.0, 1.0], needed=3) == [5, 6, 7]
    answers = {
        "alice": [(1, "left", 1000), (2, "left", 3000), (3, "skip", None), (4, "equal", 2000), (5, "left", 4000),
                  (6, "left", 500), (7, "right", None)],
        "bob": [(1, "left", None), (2, "right", None), (3, "left", None), (4, "equal", None), (5, "equal", None),
                (6, "skip", None)],
        "carol": [(1, "right", 700), (3, "left", 900), (4, "equal", 800)],
    }
    for name, given in answers.items():
        for query, choice, ms in given:
            store.answer(query, name, choice, f"client-{name}-{query}", ms=ms)
    return store


def test_labeller_stats_on_a_hand_built_store(tmp_path: Path) -> None:
    stats = stats_store(tmp_path).labeller_stats()
    assert stats["queries"] == 7 and stats["gold_queries"] == 3
    alice, bob, carol = stats["labellers"]
    # alice: 2 of her 3 gold answers right (5: left = first, 6: left = second as swapped, 7: wrong side).
    assert alice == {
        "labeller": "alice", "answers": 7, "skips": 1, "equals": 1, "ms_median": 2000.0, "ms_mean": 2100.0,
        "gold_answers": 3, "gold_correct": 2, "gold_accuracy": pytest.approx(2 / 3),
        "gold_interval": [pytest.approx(0.2077, abs=1e-4), pytest.approx(0.9385, abs=1e-4)],
        # others' non-skip answers on her non-skip ones: q1 bob same, carol not; q2 bob not;
        # q4 bob, carol same; q5 bob (equal) not; q6 bob skipped, q7 nobody: 3 of 6 pairs, 4 answers
        "agreement_answers": 4, "agreement": pytest.approx(0.5),
    }
    # bob: an equal and a skip on gold queries count as gold answers but neither right nor wrong.
    assert bob["gold_answers"] == 2 and bob["gold_correct"] == 0
    assert bob["gold_accuracy"] is None and bob["gold_interval"] is None
    assert bob["ms_median"] is None and bob["ms_mean"] is None and (bob["skips"], bob["equals"]) == (1, 2)
    # q1 1 of 2, q2 0/1, q3 (alice skipped) carol 1/1, q4 2/2, q5 0/1: 4 of 7 pairs over 5 answers
    assert bob["agreement_answers"] == 5 and bob["agreement"] == pytest.approx(4 / 7)
    # carol: q1 0/2, q3 1/1, q4 2/2
    assert (carol["answers"], carol["gold_answers"], carol["agreement_answers"]) == (3, 0, 3)
    assert carol["agreement"] == pytest.approx(3 / 5) and carol["ms_median"] == 800.0
    assert json.loads(json.dumps(stats)) == stats  # what /api/stats sends as it is
    assert LabelStore(tmp_path / "empty.sqlite").labeller_stats() == {"queries": 0, "gold_queries": 0, "labellers": []}


def test_reedrl_label_stats_prints_one_row_per_labeller_and_serves_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from reedrl.interfaces.cli import main

    stats_store(tmp_path).close()
    started = time.monotonic()
    assert main(["label", str(tmp_path), "--stats"]) == 0
    assert time.monotonic() - started < 30  # printed and exited: no server
    out = capsys.readouterr().out
    assert "7 queries, 3 of them gold" in out and "http://" not in out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[2:5]}
    assert set(rows) == {"alice", "bob", "carol"}
    # labeller, answers, skips, equal, s/label, gold right/answers, gold accuracy, [low, high], agreement, of
    assert rows["alice"] == ["alice", "7", "1", "1", "2.0", "2/3", "0.67", "[0.21,", "0.94]", "0.50", "4"]
    assert rows["bob"] == ["bob", "6", "1", "2", "-", "0/2", "-", "-", "0.57", "5"]
    assert rows["carol"][:7] == ["carol", "3", "0", "1", "0.8", "0/0", "-"]
    # A folder without a store: the existing one-line error, exit 2.
    assert main(["label", str(tmp_path / "nothing"), "--stats"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no labelling store" in err[0]


def test_exports_leave_gold_queries_out_unless_asked(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from reedrl.human.export import answer_columns, export_store
    from reedrl.interfaces.cli import main
    from reedrl.runs.config import RunConfig
    from reedrl.runs.rundir import RunDirectory

    run_dir = RunDirectory.create(tmp_path / "run", RunConfig(task="toy/point-reach", steps=1000))
    store = make_store(run_dir.path, queries=4)
    post_gold(store, [1.0, 0.0])
    while (shown := store.next_query("alice")) is not None:
        store.answer(shown.query_id, "alice", "left", f"client-{shown.query_id}")
    log = PreferenceDataset.create(run_dir.preferences_path, 2, 2, 8)  # what the trainer logged: the real four
    for query_id in range(1, 5):
        log.append(store.pair(query_id)[0], np.array([store.label(query_id)]), step=0, session=0, teacher="human")
    log.close()
    store.close()

    assert export_store(run_dir.path, tmp_path / "plain.npz") == 4
    plain = np.load(tmp_path / "plain.npz")
    assert len(plain["labels"]) == 4 and "gold" not in plain.files
    assert export_store(run_dir.path, tmp_path / "gold.npz", include_gold=True) == 6
    with_gold = np.load(tmp_path / "gold.npz")
    assert with_gold["gold"].dtype == bool and with_gold["gold"].tolist() == [False] * 4 + [True] * 2
    assert with_gold["labellers"].tolist() == ["alice"] * 6

    assert main(["label", str(run_dir.path), "--export", str(tmp_path / "cli.npz")]) == 0
    assert "exported 4 answered queries" in capsys.readouterr().out
    assert main(["label", str(run_dir.path), "--export", str(tmp_path / "cli-gold.npz"), "--include-gold"]) == 0
    assert np.load(tmp_path / "cli-gold.npz")["gold"].sum() == 2

    logged = PreferenceDataset.open(run_dir.preferences_path)
    assert "gold" not in answer_columns(run_dir.path, logged)
    assert answer_columns(run_dir.path, logged, include_gold=True)["gold"].tolist() == [False] * 4
    assert main(["preferences", str(run_dir.path), "--export", str(tmp_path / "log.npz")]) == 0
    exported = np.load(tmp_path / "log.npz")
    assert len(exported["labels"]) == 4 and "gold" not in exported.files
    assert main(["preferences", str(run_dir.path), "--export", str(tmp_path / "log-gold.npz"), "--include-gold"]) == 0
    exported = np.load(tmp_path / "log-gold.npz")
    assert exported["gold"].tolist() == [False] * 4 + [True] * 2 and exported["labellers"].tolist() == ["alice"] * 6
    assert exported["obs_1"].shape == (6, 8, 2) and int(exported["segment_length"]) == 8
    np.testing.assert_array_equal(exported["labels"][:4], logged.labels)


# ---------------------------------------------------------------------------------- an old store
# The tables as reedrl wrote them before gold queries (git show 719d976:src/reedrl/human/store.py).
OLD_SCHEMA = """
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
    segments BLOB NOT NULL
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


def old_store(path: Path, queries: int = 3) -> list[PostedQuery]:
    """A store as the old code wrote it: its schema, ``queries`` queries of session 0, the
    first answered by alice (raw sqlite3, as no code of this version writes it)."""
    path.parent.mkdir(parents=True)
    db = sqlite3.connect(path, isolation_level=None)
    db.execute("PRAGMA journal_mode=WAL")
    db.executescript(OLD_SCHEMA)
    rng = np.random.default_rng(0)
    posted = []
    for index in range(queries):
        pair, p1, p2 = toy_pair(rng, 2 * index, 2 * index + 1)
        query = PostedQuery(0, index, 0, pair, p1, p2, swapped=bool(index % 2))
        posted.append(query)
        arrays = {"obs_1": pair.first.obs[0], "act_1": pair.first.actions[0], "true_rewards_1": pair.first.true_rewards[0],
                  "obs_2": pair.second.obs[0], "act_2": pair.second.actions[0], "true_rewards_2": pair.second.true_rewards[0],
                  "start_1": pair.first.start_indices[:1], "start_2": pair.second.start_indices[:1],
                  "physics_1": p1, "physics_2": p2}
        db.execute("INSERT INTO query (key, session, idx, step, start_1, start_2, swapped, needed, created, segments)"
                   " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                   (query.key, 0, index, 0, 2 * index, 2 * index + 1, int(query.swapped), 1, time.time(), _pack(arrays)))
    db.execute("INSERT INTO answer (query, labeller, choice, answered_at, ms, client_id) VALUES (1, 'alice', 'left', ?, 1500, 'c1')",
               (time.time(),))
    db.execute("INSERT INTO meta (key, value) VALUES ('task', '\"toy/point-reach\"')")
    db.close()
    return posted


def test_a_store_written_by_the_old_schema_opens_serves_and_resumes(tmp_path: Path) -> None:
    path = tmp_path / "human" / "labels.sqlite"
    posted = old_store(path)
    store = LabelStore(path)
    columns = {row[1] for row in store._read("PRAGMA table_info(query)")}
    assert {"gold", "gold_label", "rank"} <= columns
    assert [store.query_row(i)["rank"] for i in (1, 2, 3)] == [0.0, 1.0, 2.0]  # ranked at their index
    assert [store.query_row(i)["gold"] for i in (1, 2, 3)] == [0, 0, 0]
    # Served in the old order, its answers kept; a resumed trainer posting the session again
    # finds them (same keys, same ids).
    assert store.next_query("bob").query_id == 2 and store.next_query("alice").query_id == 3  # 1 is answered
    assert store.post(posted) == [1, 2, 3] and store.done([1, 2, 3]) == [1] and store.label(1) == 1.0
    store.answer(3, "alice", "right", "c3")
    assert store.labeller_stats()["labellers"][0]["answers"] == 2
    assert LabelStore(path).query_row(3)["rank"] == 2.0  # opening it again changes nothing
    # The next session, posted by this code, works as in a new store.
    rng = np.random.default_rng(1)
    pair, p1, p2 = toy_pair(rng, 100, 101)
    (new,) = store.post([PostedQuery(1, 0, 100, pair, p1, p2, swapped=False)])
    assert store.query_row(new)["rank"] == 0.0 and store.next_query("carol").query_id == new  # 2 is leased to bob


# ---------------------------------------------------------------------------------- acceptance
MISTAKE_RATE = 0.25
MISTAKE_SEED = 0
"""An arbitrary seed (not searched for): whether each answer is a mistake is one fixed draw, so
the test is deterministic; a 95% interval would miss the true rate for one seed in twenty."""
GOLD_RUN = ["toy/point-reach", "--teacher", "human", "--seed", "3", "--steps", "1000", "--no-progress",
            "--sampler", "uniform",
            "--set", "pebble.num_seed_steps=100", "--set", "pebble.num_unsup_steps=100",
            "--set", "pebble.feedback=120", "--set", "pebble.queries_per_session=6", "--set", "pebble.session_every=40",
            "--set", "eval_every=1000", "--set", "eval_episodes=1", "--set", "checkpoint_every=1000",
            "--set", "sac.hidden_units=32", "--set", "sac.batch_size=32", "--set", "reward.max_epochs=3",
            "--set", "pebble.reset_updates=5", "--set", "threads=1",
            "--set", "human.clip_size=16", "--set", "human.fps=10", "--set", "human.gold_per_session=2"]


def mistake_choice(store: LabelStore, query_id: int) -> str:
    """The oracle's answer, flipped with probability MISTAKE_RATE: a generator seeded by the
    query's session and index, so the answers depend only on what the run posted."""
    row = store.query_row(query_id)
    oracle = oracle_choice(store, query_id)
    flip = np.random.default_rng([MISTAKE_SEED, row["session"], row["idx"]]).random() < MISTAKE_RATE
    return {"left": "right", "right": "left"}.get(oracle, oracle) if flip else oracle


def label_until_the_trainer_ends(port: int, store: LabelStore, process) -> int:
    def post(path: str, body: dict) -> dict:
        request = urllib.request.Request(f"http://127.0.0.1:{port}{path}", data=json.dumps(body).encode(),
                                         headers={"Content-Type": "application/json", "X-Reedrl": "1"})
        with urllib.request.urlopen(request, timeout=60) as response:
            return json.load(response)

    answered = 0
    deadline = time.monotonic() + 600
    while process.poll() is None and time.monotonic() < deadline:
        try:
            query = post("/api/next", {"labeller": "mistaken"})["query"]
            if query is None:
                time.sleep(0.1)
                continue
            post("/api/answer", {"query_id": query["id"], "labeller": "mistaken",
                                 "choice": mistake_choice(store, query["id"]), "client_id": f"mistaken-{query['id']}"})
            answered += 1
        except (urllib.error.URLError, ConnectionError):
            time.sleep(0.2)  # the trainer's server goes when the trainer ends
    return answered


def test_a_mistake_teachers_gold_accuracy_and_fitted_mistake_rate_hold_its_true_rate(tmp_path: Path) -> None:
    """A short toy run with two gold queries per session, answered over HTTP by a scripted
    labeller that answers as the oracle but errs with probability 0.25: the 95% interval of
    its gold accuracy holds 0.75 and that of its fitted mistake rate (--teacher-fit) 0.25.

    Deterministic: the run's seed fixes what is posted, and whether an answer is a mistake
    depends only on the query's session and index (:func:`mistake_choice`). As the oracle is
    always right on a gold pair, the gold accuracy does not even depend on
    the platform's arithmetic. 20 sessions, so that the intervals (about +-0.13 and +-0.07)
    say something."""
    from reedrl.human.server import free_port
    from reedrl.interfaces.cli import main

    port = free_port()
    trainer = start_train(tmp_path, "run", *GOLD_RUN, "--set", f"human.port={port}")
    try:
        store = wait_for_store(tmp_path / "run", 8, trainer)
        wait_healthy(f"http://127.0.0.1:{port}")
        answered = label_until_the_trainer_ends(port, store, trainer)
        _, err = trainer.communicate(timeout=300)
        assert trainer.returncode == 0, err[-3000:]
    finally:
        if trainer.poll() is None:
            os.killpg(trainer.pid, signal.SIGKILL)
    run = tmp_path / "run"
    stats = store.labeller_stats()
    # 20 sessions of 6 queries and 2 gold ones, every one answered (the gold ones waited for too)
    assert stats["queries"] == 160 and stats["gold_queries"] == 40 and answered == 160
    (mistaken,) = stats["labellers"]
    assert mistaken["gold_answers"] == 40 and mistaken["answers"] == 160
    low, high = mistaken["gold_interval"]
    assert low <= 1 - MISTAKE_RATE <= high, mistaken
    log = PreferenceDataset.open(run / "preferences.log")
    assert log.num_queries == 120  # the gold answers never reached the trainer
    gold_starts = {(r["start_1"], r["start_2"]) for r in (store.query_row(i) for i in range(1, 161)) if r["gold"]}
    # Never a pair asked before either, so no answer to a gold pair was trained on.
    assert not gold_starts & {tuple(p) for p in log.start_index_pairs().tolist()}

    assert main(["preferences", str(run), "--teacher-fit"]) == 0
    (fit,) = json.loads((run / "human" / "teacher_fit.json").read_text())
    eps_low, eps_high = fit["intervals"]["eps_mistake"]
    assert eps_low <= MISTAKE_RATE <= eps_high, fit
    assert not math.isnan(fit["eps_mistake"])
