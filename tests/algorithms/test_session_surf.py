"""SURF through the shared feedback session: stored segments of l + 2w steps labelled on their
centre, M x inv_label_ratio uniform pairs per session into a growing pool (cut with the last
session's M), the pool's segments handed to the trainer."""

import numpy as np

from reedrl.data.preferences import PreferenceDataset
from reedrl.experiments.presets import resolve_config
from reedrl.experiments.run import new_run, train
from reedrl.rewards.trainers import SURFRewardTrainer


def test_surf_sessions_store_wide_segments_label_the_centre_and_grow_the_pool(tmp_path, monkeypatch) -> None:
    overrides = {"reward_trainer": "surf", "steps": 2100, "threads": 1, "pebble.feedback": 25, "pebble.queries_per_session": 10,
                 "surf.reward_update": 5, "surf.inv_label_ratio": 3, "eval_episodes": 1, "pebble.sampler": "disagreement"}
    config = resolve_config("toy/point-reach", algo="pebble", overrides=overrides)
    length, w = config.pebble.segment_length, config.surf.window
    seen = []
    original = SURFRewardTrainer.train

    def record(self, *arrays, batch_size=None, unlabelled=None):
        seen.append((arrays[0].shape, None if unlabelled is None else unlabelled[0].shape, len(self.pool)))
        return original(self, *arrays, batch_size=batch_size, unlabelled=unlabelled)

    monkeypatch.setattr(SURFRewardTrainer, "train", record)
    run_dir = new_run(config, tmp_path)
    summary = train(run_dir, progress=False)
    assert summary["feedback_used"] == 25  # sessions at 1000, 1500, 2000 of M = 10, 10, 5
    S = length + 2 * w
    # the pool gets M * 3 pairs per session (the last one's cut M: 5 * 3), never cleared
    assert [(p[0], u[0], n) for p, u, n in seen] == [(10, 30, 30), (20, 60, 60), (25, 75, 75)]
    assert all(p[1] == S and u[1] == S for p, u, _ in seen)

    log = PreferenceDataset.open(run_dir.preferences_path)
    assert log.segment_length == S
    r1 = log._columns["true_rewards_1"].values
    r2 = log._columns["true_rewards_2"].values
    centre = (r1[:, w : S - w].sum(1), r2[:, w : S - w].sum(1))
    np.testing.assert_array_equal(log.labels, (centre[0] > centre[1]).astype(np.float32))  # the oracle on the centre only
