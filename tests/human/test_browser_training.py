"""Online training labelled in a real browser: a short PEBBLE run on DMC walker-walk.

- a scripted labeller in the page, answering as the oracle would, drives the run to its end,
  and the run matches the oracle-teacher run of the same seed (labels, reward accuracy,
  evaluation), although
- the trainer is SIGKILLed mid-session and resumed: it asks only the unanswered queries again.

(The docs' screenshot, docs/human-labelling.png, is taken by ``benchmarks/human_clips.py
--screenshot``: a walker session at the default clip settings.)
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from reedrl.data.preferences import PreferenceDataset
from reedrl.human.export import answer_columns
from reedrl.human.server import free_port
from tests.human.helpers import (
    HUMAN_TINY,
    SRC,
    oracle_choice,
    start_train,
    wait_for_store,
    wait_healthy,
)
from tests.human.test_browser import KEYS, open_page, press, wait_playing, wait_query


def finish(process, timeout: float = 300) -> str:
    out, err = process.communicate(timeout=timeout)
    assert process.returncode == 0, err[-3000:]
    return err


def resume(run_dir: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.Popen([sys.executable, "-m", "reedrl", "train", "--resume", str(run_dir), "--no-progress"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_an_oracle_like_labeller_drives_a_pebble_run_through_a_sigkill_like_the_oracle(browser, tmp_path: Path) -> None:
    """Two sessions of four queries. Two answers into the first session the trainer is
    SIGKILLed; the resumed trainer asks only the two unanswered queries, and the run, labelled
    in the browser as the oracle would, ends exactly as the oracle-teacher run."""
    port = free_port()
    oracle = start_train(tmp_path, "oracle", "walker-walk", "--teacher", "oracle", *HUMAN_TINY)
    human = start_train(tmp_path, "human", "walker-walk", "--teacher", "human", "--set", f"human.port={port}", *HUMAN_TINY)
    run_dir = tmp_path / "human"
    context = None
    try:
        store = wait_for_store(run_dir, 4, human)
        wait_healthy(f"http://127.0.0.1:{port}")
        context, page = open_page(browser, port, "scripted-oracle")
        before, shown = [], None
        for _ in range(2):
            shown = wait_query(page, after=shown, timeout=180_000)
            if not before:
                wait_playing(page)
            before.append(shown)
            press(page, KEYS[oracle_choice(store, shown)])
        os.killpg(human.pid, signal.SIGKILL)  # mid-session: two of its four queries answered
        human.wait(timeout=10)
        page.wait_for_function("() => window.reedrl.state === 'offline'", timeout=30_000)
        assert "server offline" in page.text_content("#banner")
        assert not (run_dir / "summary.json").exists()
        # The resumed trainer starts the server again on the same port; the page reconnects.
        human = resume(run_dir)
        after, shown = [], None
        for _ in range(6):
            shown = wait_query(page, after=shown, timeout=180_000)
            after.append(shown)
            press(page, KEYS[oracle_choice(store, shown)])
        err = finish(human)
        finish(oracle)
    finally:
        if context is not None:
            context.close()
        for process in (human, oracle):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
    assert "label this run at http://127.0.0.1:" in err  # the resumed trainer's log:
    # The resumed server is up before the trainer has restored its session, so the page may
    # answer a third query before the session-0 line is printed: that line says 2 or 1 left.
    # Either way the two answers given before the SIGKILL were kept, not asked again.
    waiting = {int(s): (int(left), int(done)) for s, left, done in
               re.findall(r"session (\d+): waiting for (\d+) labels at \S+ \((\d+)/4\)", err)}
    assert all(left + done == 4 for left, done in waiting.values()), err
    assert 1 in waiting and (0 not in waiting or waiting[0][1] >= 2), err
    # Only the unanswered queries were asked again: the resumed session posted the same four.
    assert sorted(after[:2]) == [i for i in (1, 2, 3, 4) if i not in before]
    assert len(store._read("SELECT id FROM query")) == 8 and len(store.answers()) == 8  # each answered once
    got, want = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("human", "oracle"))
    assert got["feedback_labelled"] == want["feedback_labelled"] == 8
    assert got["reward_accuracy"] == want["reward_accuracy"]
    assert got["final_eval_return"] == want["final_eval_return"]
    human_log, oracle_log = (PreferenceDataset.open(tmp_path / name / "preferences.log") for name in ("human", "oracle"))
    np.testing.assert_array_equal(human_log.labels, oracle_log.labels)
    np.testing.assert_array_equal(human_log.start_index_pairs(), oracle_log.start_index_pairs())
    exported = answer_columns(run_dir, human_log)
    assert exported["labellers"].tolist() == ["scripted-oracle"] * 8 and (exported["answer_ms"] >= 0).all()
