"""SURF with the human teacher: the person is shown, and judges, only the labelled centre of
SURF's stored l + 2w segments; an oracle-like labeller then gives the oracle run's labels."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi")

from reedrl.data.preferences import PreferenceDataset  # noqa: E402
from tests.human.helpers import label_beside_an_oracle_run  # noqa: E402

WINDOW, LENGTH = 3, 8
SURF = [
    "toy/point-reach", "--algo", "pebble", "--reward-trainer", "surf", "--steps", "600", "--no-progress",
    "--feedback", "8", "--set", "pebble.queries_per_session=4", "--set", "pebble.segment_length=8",
    "--set", f"surf.window={WINDOW}", "--set", "surf.crop_range=2",
    "--set", "eval_every=600", "--set", "eval_episodes=1", "--set", "checkpoint_every=200",
    "--set", "sac.hidden_units=32", "--set", "sac.batch_size=32", "--set", "pebble.num_seed_steps=100",
    "--set", "pebble.num_unsup_steps=100", "--set", "pebble.session_every=200", "--set", "pebble.reset_updates=5",
    "--set", "reward.hidden_units=32", "--set", "surf.reward_update=4", "--set", "threads=1", "--set", "human.clip_size=32",
]


def test_surf_labelled_by_an_oracle_like_person_on_the_centre_matches_the_oracle_run(tmp_path: Path) -> None:
    store = label_beside_an_oracle_run(tmp_path, SURF, 4, 8, window=WINDOW)
    # The clips hold the centre only: l states out of the l + 2w stored (toy state = observation).
    arrays = store.arrays(1)
    assert arrays["obs_1"].shape[-2] == LENGTH + 2 * WINDOW and arrays["physics_1"].shape[-2] == LENGTH
    np.testing.assert_allclose(arrays["physics_1"], arrays["obs_1"][..., WINDOW:WINDOW + LENGTH, :], atol=1e-6)
    logs = [PreferenceDataset.open(tmp_path / name / "preferences.log") for name in ("human", "oracle")]
    np.testing.assert_array_equal(logs[0].labels, logs[1].labels)
    got, want = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("human", "oracle"))
    for key in ("feedback_labelled", "reward_accuracy", "final_eval_return"):
        assert got[key] == want[key], key
