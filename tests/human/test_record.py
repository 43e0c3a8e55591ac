"""Relabelling a synthetic-teacher run (``human.record``): the run keeps its queries and their
simulator states, changes nothing else, and people label them afterwards with ``reedrl label``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")
pytest.importorskip("httpx")
from fastapi.testclient import TestClient  # noqa: E402

from reedrl.data.preferences import PreferenceDataset  # noqa: E402
from reedrl.human.server import create_app, open_run  # noqa: E402
from tests.conftest import cli_env, run_cli  # noqa: E402
from tests.human.helpers import oracle_choice  # noqa: E402

QUERIES, FEEDBACK = 4, 8
ORACLE = [
    "train", "toy/point-reach", "--algo", "pebble", "--teacher", "oracle", "--steps", "600", "--no-progress",
    "--feedback", str(FEEDBACK), "--set", f"pebble.queries_per_session={QUERIES}", "--set", "pebble.segment_length=8",
    "--set", "eval_every=600", "--set", "eval_episodes=1", "--set", "checkpoint_every=200",
    "--set", "sac.hidden_units=32", "--set", "sac.batch_size=32", "--set", "pebble.num_seed_steps=100",
    "--set", "pebble.num_unsup_steps=100", "--set", "pebble.session_every=200", "--set", "pebble.reset_updates=5",
    "--set", "reward.hidden_units=32", "--set", "threads=1", "--set", "human.clip_size=32",
]
HEADERS = {"X-Reedrl": "1"}


def test_a_recorded_oracle_run_is_unchanged_and_people_relabel_its_queries_afterwards(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    trainers = {
        name: subprocess.Popen([sys.executable, "-m", "reedrl", *ORACLE, *extra, "--out", str(runs), "--name", name],
                               env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name, extra in (("plain", []), ("recorded", ["--set", "human.record=true"]))
    }
    for name, trainer in trainers.items():
        _, err = trainer.communicate(timeout=300)
        assert trainer.returncode == 0, f"{name}: {err[-2000:]}"
    # Recording draws nothing and changes nothing the loop reads: the same labels and results.
    plain, recorded = (PreferenceDataset.open(runs / name / "preferences.log") for name in ("plain", "recorded"))
    np.testing.assert_array_equal(plain.labels, recorded.labels)
    np.testing.assert_array_equal(plain.start_index_pairs(), recorded.start_index_pairs())
    got, want = (json.loads((runs / name / "summary.json").read_text()) for name in ("recorded", "plain"))
    for key in ("feedback_labelled", "reward_accuracy", "final_eval_return"):
        assert got[key] == want[key], key
    assert not (runs / "plain" / "human").exists()

    # Every logged query is in the store, in order, with its segments' states (toy: the positions).
    store, clips, settings = open_run(runs / "recorded")
    assert store.meta()["trainer_status"] == "finished"
    rows = [store.query_row(i) for i in range(1, FEEDBACK + 1)]
    assert [(r["start_1"], r["start_2"]) for r in rows] == [tuple(p) for p in recorded.start_index_pairs().tolist()]
    assert [(r["session"], r["idx"]) for r in rows] == [(s, i) for s in range(FEEDBACK // QUERIES) for i in range(QUERIES)]
    arrays = store.arrays(1)
    np.testing.assert_allclose(arrays["physics_1"], arrays["obs_1"], atol=1e-6)

    # A person relabels them all over HTTP (answering as the oracle would) ...
    settings.allowed_hosts = ("testserver",)
    client = TestClient(create_app(store, clips, settings))
    answered = 0
    while (query := client.post("/api/next", json={"labeller": "ana"}, headers=HEADERS).json()["query"]) is not None:
        clip = client.get(query["left"])
        assert clip.status_code == 200, clip.text  # the clip renders from the recorded states
        body = {"query_id": query["id"], "labeller": "ana", "choice": oracle_choice(store, query["id"]), "client_id": f"relabel-ana-{query['id']}"}
        reply = client.post("/api/answer", json=body, headers=HEADERS)
        assert reply.status_code == 200, reply.text
        answered += 1
    assert answered == FEEDBACK
    # ... and the export has her labels beside the segments: the oracle's, as she answered like it.
    result = run_cli("label", str(runs / "recorded"), "--export", str(tmp_path / "ana.npz"), timeout=120)
    assert result.returncode == 0, result.stderr
    exported = np.load(tmp_path / "ana.npz")
    np.testing.assert_array_equal(exported["labels"], recorded.labels)
    assert set(exported["labellers"].tolist()) == {"ana"}


def test_labelling_a_run_that_recorded_nothing_and_bad_record_settings_are_one_line_errors(tmp_path: Path) -> None:
    (tmp_path / "run").mkdir()
    result = run_cli("label", str(tmp_path / "run"), timeout=120)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert "human.record=true" in result.stderr
    bad = run_cli(*ORACLE[:4], "--set", "human.record=maybe", "--print-config", timeout=120)
    assert bad.returncode == 2 and "human.record" in bad.stderr
    sharded = run_cli("train", "walker-walk", "--algo", "prefppo", "--set", "human.record=true",
                      "--set", "prefppo.vector_env=sharded", "--print-config", timeout=120)
    assert sharded.returncode == 2 and "human.record=true" in sharded.stderr and "vector_env=sync" in sharded.stderr
