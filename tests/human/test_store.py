"""The labelling store: labels from choices, resume keys, and kill safety."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from reedrl.human.store import Conflict, LabelStore, NotFound, StoreError, combine, label_of
from tests.human.helpers import SRC, make_store, post_session


def test_choices_map_to_first_segment_labels_through_the_recorded_swap() -> None:
    assert label_of("left", swapped=False) == 1.0 and label_of("right", swapped=False) == 0.0
    assert label_of("left", swapped=True) == 0.0 and label_of("right", swapped=True) == 1.0
    assert label_of("equal", swapped=True) == 0.5 and math.isnan(label_of("skip", swapped=False))
    assert combine([1.0, 0.0, math.nan]) == 0.5 and math.isnan(combine([math.nan]))


def test_a_skip_is_an_answer_not_a_missing_label(tmp_path: Path) -> None:
    # SQLite stores a float NaN as NULL: a skip must still count as answered.
    store = make_store(tmp_path, queries=1)
    shown = store.next_query("alice")
    store.answer(shown.query_id, "alice", "skip", "client-skip-1")
    assert store.done([shown.query_id]) == [shown.query_id]
    assert store.next_query("alice") is None
    reopened = LabelStore(store.path)
    assert reopened.done([shown.query_id]) == [shown.query_id] and math.isnan(reopened.label(shown.query_id))


def test_posting_a_session_again_keeps_its_answers(tmp_path: Path) -> None:
    store = make_store(tmp_path, queries=3)
    first = store.next_query("alice")
    store.answer(first.query_id, "alice", "left", "client-left-1")
    again = post_session(store, session=0, queries=3)  # a resumed trainer posts the same queries
    assert again == [1, 2, 3]
    assert store.done(again) == [first.query_id]
    assert store.next_query("alice").query_id != first.query_id


def test_store_refusals(tmp_path: Path) -> None:
    store = make_store(tmp_path, queries=1)
    with pytest.raises(NotFound):
        store.answer(42, "alice", "left", "client-nf-1")
    with pytest.raises(StoreError):
        store.answer(1, "alice", "maybe", "client-bad-1")
    with pytest.raises(StoreError):
        store.next_query("robert'); DROP TABLE answer;--")
    store.answer(1, "alice", "left", "client-ok-1")
    with pytest.raises(Conflict):
        store.answer(1, "bob", "left", "client-ok-2")  # needs one answer; it has it
    with pytest.raises(Conflict):
        store.answer(1, "alice", "right", "client-ok-1")  # a client id reused for another answer


ANSWERER = textwrap.dedent(
    """
    import sys
    from reedrl.human.store import LabelStore
    store = LabelStore(sys.argv[1])
    while (shown := store.next_query("alice")) is not None:
        store.answer(shown.query_id, "alice", "left", f"client-{shown.query_id}")
        print(shown.query_id, flush=True)  # acknowledged only after the commit
    print("done", flush=True)
    """
)


def test_every_acknowledged_answer_survives_a_sigkill(tmp_path: Path) -> None:
    store = make_store(tmp_path, queries=400)
    store.close()
    process = subprocess.Popen(
        [sys.executable, "-c", ANSWERER, str(tmp_path / "human" / "labels.sqlite")],
        stdout=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=str(SRC)), start_new_session=True,
    )
    acknowledged = []
    deadline = time.monotonic() + 60
    assert process.stdout is not None
    while len(acknowledged) < 25 and time.monotonic() < deadline:
        line = process.stdout.readline().strip()
        assert line and line != "done", "the answerer finished before it was killed"
        acknowledged.append(int(line))
    os.killpg(process.pid, signal.SIGKILL)  # mid-stream: it is answering the next one
    process.wait(timeout=10)
    assert process.returncode == -signal.SIGKILL
    reopened = LabelStore(tmp_path / "human" / "labels.sqlite")
    answered = reopened.answered()
    assert set(acknowledged) <= set(answered)
    assert len(answered) <= len(acknowledged) + 1  # at most the one committed before its print
    assert len({a["query"] for a in reopened.answers()}) == len(reopened.answers())  # no duplicates
