"""SURF through the shared feedback session: stored segments of l + 2w steps labelled on their
centre, M x inv_label_ratio uniform pairs per session into a growing pool (cut with the last
session's M), the pool's segments handed to the trainer."""

import copy

import numpy as np
import pytest

from reedrl import registry
from reedrl.algorithms.pebble import LoopState
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.replay import ReplayBuffer
from reedrl.human.config import HUMAN_TEACHER
from reedrl.queries import make_sampler
from reedrl.rewards.trainers import SURFRewardTrainer
from reedrl.runs.presets import resolve_config
from reedrl.runs.train import build_components, new_run, train
from reedrl.teachers import TEACHER_PRESETS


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


# ---------------------------------------------------------------------- every sampler x every synthetic teacher
SAMPLER_NAMES = sorted(registry.names("sampler"))  # a new sampler or preset is covered as soon as it is registered
SYNTHETIC_TEACHERS = sorted(name for name in TEACHER_PRESETS if name != HUMAN_TEACHER)
LABEL_VALUES = (0.0, 0.5, 1.0)


def _fill_toy_buffer(buffer: ReplayBuffer, episode_length: int, episodes: int, rng: np.random.Generator) -> None:
    """Hand-built episodes: quiet ones alternate with rich ones (per-step rewards N(1, 2), so the
    centre l steps and the whole l + 2w often disagree). Quiet episodes have ground-truth reward
    0 at every step (exact ties) or tiny rewards N(0, 0.01) (no tie, but below the skip and
    equal thresholds, so those teachers' rules fire). Observations are random, so the k-center
    samplers have distances to work with."""
    for episode in range(episodes):
        if episode % 2:
            rewards = rng.normal(1.0, 2.0, episode_length)
        else:
            rewards = np.zeros(episode_length) if episode % 4 == 0 else rng.normal(0.0, 0.01, episode_length)
        obs = rng.uniform(-1, 1, (episode_length + 1, buffer.obs_dim)).astype(np.float32)
        actions = rng.uniform(-1, 1, (episode_length, buffer.act_dim)).astype(np.float32)
        for t in range(episode_length):
            buffer.add(obs[t], actions[t], 0.0, float(rewards[t]), obs[t + 1], False, t == episode_length - 1)


@pytest.mark.parametrize("teacher", SYNTHETIC_TEACHERS)
@pytest.mark.parametrize("sampler", SAMPLER_NAMES)
def test_surf_sessions_work_with_every_sampler_and_synthetic_teacher(tmp_path, monkeypatch, sampler, teacher) -> None:
    M, ratio = 10, 3
    overrides = {"reward_trainer": "surf", "threads": 1, "eval_episodes": 1, "pebble.sampler": sampler, "pebble.teacher": teacher,
                 "pebble.queries_per_session": M, "pebble.feedback": 2 * M, "pebble.reward_probe_size": 0,
                 "surf.reward_update": 5, "surf.inv_label_ratio": ratio}
    config = resolve_config("toy/point-reach", algo="pebble", overrides=overrides)
    parts = build_components(config, new_run(config, tmp_path), resume=False)
    learner = parts.learner
    assert type(learner.sampler) is type(make_sampler(sampler)) and learner.teacher.name == teacher
    assert isinstance(learner.reward_trainer, SURFRewardTrainer)
    length, w = config.pebble.segment_length, config.surf.window
    S = length + 2 * w
    assert w > 0 and config.stored_segment_length == S and learner.teacher.segment_length == length

    buffer, log, pool = parts.buffer, learner.preferences, learner.reward_trainer.pool
    episode_length = parts.env.episode_length
    _fill_toy_buffer(buffer, episode_length, episodes=12, rng=np.random.default_rng(0))
    mean_return = float(buffer.recent_episode_returns(config.pebble.reference_episodes).mean())

    # Replicas of the teacher, same random stream and thresholds: one is shown the centre l
    # steps, the other the whole stored l + 2w (SURF must not label on that).
    centre_teacher, wide_teacher = copy.deepcopy(learner.teacher), copy.deepcopy(learner.teacher)

    selected, trained = [], []
    select = learner.sampler.select

    def spy_select(candidates, num_queries, *args):
        selected.append((len(candidates), candidates.first.obs.shape[1], candidates.second.obs.shape[1], num_queries))
        return select(candidates, num_queries, *args)

    monkeypatch.setattr(learner.sampler, "select", spy_select)
    original_train = SURFRewardTrainer.train

    def spy_train(self, *arrays, batch_size=None, unlabelled=None):
        trained.append((arrays[0].shape, arrays[2].shape, None if unlabelled is None else (unlabelled[0].shape, unlabelled[2].shape)))
        return original_train(self, *arrays, batch_size=batch_size, unlabelled=unlabelled)

    monkeypatch.setattr(SURFRewardTrainer, "train", spy_train)

    session = learner.session
    assert session.stored_length == S and session.unlabelled is pool
    state = LoopState(step=len(buffer))
    all_labels, wide_labels = [], []
    for i, first in enumerate((True, False)):  # the loop's first session is uniform, later ones use the sampler
        labelled_before, queries_before = log.num_labelled, log.num_queries
        metrics = session.run(state, buffer, first)

        pairs, _ = log.session_queries(state.sessions)
        labels = log.session_labels(state.sessions)
        assert len(pairs) == M and labels.shape == (M,)
        for seg in (pairs.first, pairs.second):  # stored: contiguous l + 2w steps of the buffer
            assert seg.obs.shape == (M, S, buffer.obs_dim) and seg.actions.shape == (M, S, buffer.act_dim)
            assert seg.true_rewards.shape == (M, S)
            index = seg.start_indices[:, None] + np.arange(S)
            np.testing.assert_array_equal(seg.obs, buffer.obs[index])
            np.testing.assert_array_equal(seg.true_rewards, buffer.true_rewards[index])
        r1, r2 = pairs.first.true_rewards, pairs.second.true_rewards

        # the labels are the teacher's on the centre l steps (every rule: skip, equal, myopia, noise)
        centre_teacher.update_reference(mean_return)
        np.testing.assert_array_equal(labels, centre_teacher.label(r1[:, w : S - w], r2[:, w : S - w]).astype(np.float32))
        wide_teacher.update_reference(mean_return)
        wide_labels.append(wide_teacher.label(r1, r2))
        all_labels.append(labels)

        # rules that hold whatever the random stream: values, skips and exact centre ties
        skipped = np.isnan(labels)
        assert np.isin(labels[~skipped], LABEL_VALUES).all()
        returns_1, returns_2 = r1[:, w : S - w].sum(1), r2[:, w : S - w].sum(1)
        if learner.teacher.config.eps_skip == 0:
            assert not skipped.any()
        else:
            np.testing.assert_array_equal(skipped, np.maximum(returns_1, returns_2) < learner.teacher.thres_skip)
        if learner.teacher.config.gamma == 1:
            assert (labels[~skipped & (returns_1 == returns_2)] == 0.5).all()

        # counts: M queries logged, the non-skipped ones labelled, M * inv_label_ratio unlabelled pairs
        assert metrics["feedback/session_skipped"] == skipped.sum()
        assert log.num_queries == queries_before + M
        assert log.num_labelled == labelled_before + M - skipped.sum()
        assert state.feedback_used == (i + 1) * M
        assert state.feedback_labelled == log.num_labelled
        assert len(pool) == (i + 1) * M * ratio
        state.sessions += 1

    # the sampler ranked M * candidate_multiplier candidates of l + 2w steps at the second session
    assert selected == [(M * learner.sampler.candidate_multiplier, S, S, M)]
    # the trainer got every labelled pair and the whole pool, all of l + 2w steps
    labelled_counts = np.cumsum([np.count_nonzero(~np.isnan(labels)) for labels in all_labels])
    expected = [((n, S, buffer.obs_dim), (n, S, buffer.act_dim), ((k * M * ratio, S, buffer.obs_dim), (k * M * ratio, S, buffer.act_dim)))
                for k, n in zip((1, 2), labelled_counts, strict=True) if n > 0]
    assert trained == expected
    # the data is such that the whole l + 2w would have labelled differently: the check above discriminates
    stored, wide = np.concatenate(all_labels), np.concatenate(wide_labels).astype(np.float32)
    assert np.isnan(stored).sum() + np.isin(stored, LABEL_VALUES).sum() == 2 * M
    if learner.teacher.config.deterministic:
        assert not np.array_equal(stored, wide, equal_nan=True)
