"""``human.mode=async`` end to end: training goes on while a session's queries wait; the
answers given later are picked up, and the unanswered ones stay posted after the run."""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")

from reedrl.human.server import free_port  # noqa: E402
from reedrl.interfaces.cli import main  # noqa: E402
from tests.human.helpers import label_over_http, start_train, wait_for_store, wait_healthy  # noqa: E402

TOY = [
    "toy/point-reach", "--algo", "pebble", "--steps", "400", "--no-progress", "--teacher", "human",
    "--set", "human.mode=async", "--set", "human.clip_size=32",
    "--set", "eval_every=400", "--set", "eval_episodes=1", "--set", "checkpoint_every=100",
    "--set", "sac.hidden_units=32", "--set", "sac.batch_size=32",
    "--set", "pebble.num_seed_steps=100", "--set", "pebble.num_unsup_steps=100",
    "--set", "pebble.feedback=8", "--set", "pebble.queries_per_session=4", "--set", "pebble.session_every=100",
    "--set", "pebble.segment_length=10", "--set", "pebble.reset_updates=5", "--set", "pebble.reward_probe_size=0",
    "--set", "reward.max_epochs=5", "--set", "threads=1",
]


def test_async_mode_trains_on_without_waiting_and_keeps_the_rest_posted(tmp_path: Path, capsys) -> None:
    port = free_port()
    trainer = start_train(tmp_path, "run", *TOY, "--set", f"human.port={port}")
    run_dir = tmp_path / "run"
    try:
        store = wait_for_store(run_dir, 4, trainer)
        wait_healthy(f"http://127.0.0.1:{port}")
        started = time.monotonic()
        assert len(label_over_http(port, store, 4, trainer)) == 4  # the first session waits for these
        _, err = trainer.communicate(timeout=300)
        assert trainer.returncode == 0, err[-3000:]
    finally:
        if trainer.poll() is None:
            os.killpg(trainer.pid, signal.SIGKILL)
    assert time.monotonic() - started < 240
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["feedback_used"] == 8 and summary["feedback_labelled"] == 4  # session 1 was not waited for
    assert "session 1: waiting" not in err
    assert store.progress()["open"] == 4  # still posted: `reedrl label RUN` serves them
    for shown in iter(lambda: store.next_query("later"), None):
        store.answer(shown.query_id, "later", "equal", f"client-{shown.query_id}-later")
    assert main(["label", str(run_dir), "--export", str(tmp_path / "all.npz")]) == 0
    exported = np.load(tmp_path / "all.npz")
    assert len(exported["labels"]) == 8 and exported["labellers"].tolist().count("later") == 4
