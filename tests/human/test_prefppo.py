"""PrefPPO (+ REED + RUNE, disagreement sampling) with the human teacher: the vector envs'
simulator states reach the clips, and an oracle-like labeller (over HTTP) gives the oracle
run's labels and result."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")

from reedrl.data.preferences import PreferenceDataset  # noqa: E402
from tests.human.helpers import label_beside_an_oracle_run  # noqa: E402

PPO = [
    "toy/point-reach", "--algo", "prefppo", "--steps", "900", "--no-progress", "--feedback", "8",
    "--set", "eval_every=900", "--set", "eval_episodes=1", "--set", "checkpoint_every=300",
    "--set", "prefppo.num_envs=6", "--set", "ppo.n_steps=50", "--set", "prefppo.unsup_steps=300",
    "--set", "pebble.session_every=300", "--set", "pebble.queries_per_session=4", "--set", "pebble.segment_length=10",
    "--set", "ppo.hidden_units=32", "--set", "ppo.batch_size=64", "--set", "ppo.n_epochs=2", "--set", "ppo.unsuper_n_epochs=2",
    "--set", "reward.max_epochs=2", "--set", "reward.hidden_units=32", "--set", "threads=1", "--set", "human.clip_size=32",
    # with REED, RUNE and an uncertainty sampler: they plug into the same session as the human teacher
    "--aux", "reed-contrastive", "--bonus", "rune", "--sampler", "disagreement",
    "--set", "reed.epochs=1", "--set", "reed.batch_size=32",
]


def test_prefppo_labelled_by_an_oracle_like_person_matches_the_oracle_run(tmp_path: Path) -> None:
    store = label_beside_an_oracle_run(tmp_path, PPO, 4, 8)
    got, want = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("human", "oracle"))
    for key in ("feedback_labelled", "reward_accuracy", "final_eval_return"):
        assert got[key] == want[key], key
    logs = [PreferenceDataset.open(tmp_path / name / "preferences.log") for name in ("human", "oracle")]
    np.testing.assert_array_equal(logs[0].labels, logs[1].labels)
    # The clips show the states the segments were recorded in: the toy state is the observation.
    arrays = store.arrays(1)
    np.testing.assert_allclose(arrays["physics_1"], arrays["obs_1"], atol=1e-6)
