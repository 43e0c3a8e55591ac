"""Online training labelled in a real browser: a short PEBBLE run on DMC walker-walk.

- a scripted labeller in the page, answering as the oracle would, drives the run to its end,
  and the run matches the oracle-teacher run of the same seed (labels, reward accuracy,
  evaluation);
- the trainer SIGKILLed mid-session and resumed asks only the unanswered queries again.

The README's screenshot (docs/human-labelling.png) is taken here: REEDRL_UPDATE_SCREENSHOT=1
writes it into the checkout.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from reedrl.data.preferences import PreferenceDataset
from reedrl.human.server import free_port
from reedrl.human.store import LabelStore
from tests.human.helpers import (
    HUMAN_TINY,
    SRC,
    oracle_choice,
    start_train,
    wait_for_store,
    wait_healthy,
)
from tests.human.test_browser import KEYS, open_page, press, wait_playing, wait_query

SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "human-labelling.png"


def finish(process, timeout: float = 300) -> str:
    out, err = process.communicate(timeout=timeout)
    assert process.returncode == 0, err[-3000:]
    return err


def test_an_oracle_like_labeller_in_the_browser_drives_a_pebble_run_like_the_oracle(browser, tmp_path: Path) -> None:
    port = free_port()
    oracle = start_train(tmp_path, "oracle", "walker-walk", "--teacher", "oracle", *HUMAN_TINY)
    human = start_train(tmp_path, "human", "walker-walk", "--teacher", "human", "--set", f"human.port={port}", *HUMAN_TINY)
    try:
        store = wait_for_store(tmp_path / "human", 4, human)
        wait_healthy(f"http://127.0.0.1:{port}")
        context, page = open_page(browser, port, "scripted-oracle")
        shown, labelled = None, 0
        while labelled < 8:
            shown = wait_query(page, after=shown, timeout=180_000)
            if labelled == 0:
                wait_playing(page)
                page.screenshot(path=str(tmp_path / "human-labelling.png"), full_page=True)
            press(page, KEYS[oracle_choice(store, shown)])
            labelled += 1
        context.close()
        err = finish(human)
        finish(oracle)
    finally:
        for process in (human, oracle):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
    assert "label this run at http://127.0.0.1:" in err and "waiting for 4 labels" in err
    got, want = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("human", "oracle"))
    assert got["feedback_labelled"] == want["feedback_labelled"] == 8
    assert got["reward_accuracy"] == want["reward_accuracy"]
    assert got["final_eval_return"] == want["final_eval_return"]
    human_log, oracle_log = (PreferenceDataset.open(tmp_path / name / "preferences.log") for name in ("human", "oracle"))
    np.testing.assert_array_equal(human_log.labels, oracle_log.labels)
    np.testing.assert_array_equal(human_log.start_index_pairs(), oracle_log.start_index_pairs())
    if os.environ.get("REEDRL_UPDATE_SCREENSHOT") == "1":
        SCREENSHOT.parent.mkdir(exist_ok=True)
        shutil.copy(tmp_path / "human-labelling.png", SCREENSHOT)


def test_a_sigkilled_trainer_resumed_asks_only_the_unanswered_queries(browser, tmp_path: Path) -> None:
    port = free_port()
    args = ["walker-walk", "--teacher", "human", "--set", f"human.port={port}", *HUMAN_TINY, "--steps", "300",
            "--set", "pebble.feedback=4"]
    trainer = start_train(tmp_path, "run", *args)
    run_dir = tmp_path / "run"
    context = None
    try:
        store = wait_for_store(run_dir, 4, trainer)
        wait_healthy(f"http://127.0.0.1:{port}")
        context, page = open_page(browser, port)
        before = []
        shown = None
        for key in ("1", "2"):
            shown = wait_query(page, after=shown, timeout=180_000)
            before.append(shown)
            press(page, key)
        os.killpg(trainer.pid, signal.SIGKILL)  # mid-session: two of its four queries answered
        trainer.wait(timeout=10)
        page.wait_for_function("() => window.reedrl.state === 'offline'", timeout=30_000)
        assert not (run_dir / "summary.json").exists()

        # The resumed trainer starts the server again on the same port; the page reconnects.
        env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
        trainer = subprocess.Popen([sys.executable, "-m", "reedrl", "train", "--resume", str(run_dir), "--no-progress"],
                                   env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
        after = []
        shown = None
        for key in ("e", "1"):
            shown = wait_query(page, after=shown, timeout=180_000)
            after.append(shown)
            press(page, key)
        finish(trainer)
    finally:
        if context is not None:
            context.close()
        if trainer.poll() is None:
            os.killpg(trainer.pid, signal.SIGKILL)
    store = LabelStore(run_dir / "human" / "labels.sqlite")
    assert len(store._read("SELECT id FROM query")) == 4  # the resumed session posted the same four queries
    assert not set(before) & set(after) and sorted(before + after) == [1, 2, 3, 4]
    assert len(store.answers()) == 4  # each answered once
    log = PreferenceDataset.open(run_dir / "preferences.log")
    assert log.num_queries == 4
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["feedback_used"] == 4 and summary["feedback_labelled"] == 4
