"""The preference learner on hand-built inputs: when sessions are due (PEBBLE's every-step
check and PrefPPO's rollout boundaries), the reward an agent trains on with RUNE's bonus, and
its part of a checkpoint."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reedrl.agents import StateEntropyReward
from reedrl.algorithms.loop import LoopState
from reedrl.algorithms.preference import PreferenceLearner
from reedrl.algorithms.session import FeedbackSchedule, FeedbackSession
from reedrl.data.preferences import PreferenceDataset
from reedrl.queries import make_sampler
from reedrl.rewards import PreferenceRewardTrainer, RewardEnsemble, RewardModelConfig
from reedrl.rewards.rune import RuneBonus, RuneConfig
from reedrl.teachers import make_teacher

OBS, ACT = 3, 2


def make_learner(tmp_path, first: int = 100, every: int = 50, feedback: int = 30, bonus: RuneBonus | None = None):
    tmp_path.mkdir(parents=True, exist_ok=True)
    schedule = FeedbackSchedule(feedback=feedback, queries_per_session=10, first_session_step=first, session_every=every,
                                segment_length=5, recent_episodes=10, reference_episodes=2, reward_batch_size=None)
    config = RewardModelConfig(hidden_units=8, hidden_layers=1)
    model = RewardEnsemble(OBS, ACT, config, "cpu", torch.Generator().manual_seed(0))
    session = FeedbackSession(
        schedule, model, PreferenceRewardTrainer(model, config, np.random.default_rng(0)),
        make_teacher("oracle", segment_length=5, episode_length=20, seed=0), make_sampler("uniform"),
        PreferenceDataset.create(tmp_path / "preferences.log", OBS, ACT, 5), [],
        {name: np.random.default_rng(i) for i, name in enumerate(("segments", "sampler", "hooks", "unlabelled"))},
    )
    return PreferenceLearner(session, StateEntropyReward(), bonus=bonus)


def session_steps(learner: PreferenceLearner, check_every: int, steps: int, queries: int = 10) -> list[int]:
    """The steps a loop that asks at every ``check_every``-th step holds sessions at."""
    state, held = LoopState(), []
    for step in range(0, steps, check_every):
        state.step = step
        if learner.session_due(state):
            held.append(step)
            state.sessions += 1
            state.feedback_used += queries
    return held


def test_pebble_sessions_fall_at_the_first_step_then_every_k_while_feedback_remains(tmp_path) -> None:
    learner = make_learner(tmp_path, first=100, every=50, feedback=30)
    assert session_steps(learner, check_every=1, steps=400) == [100, 150, 200]  # 3 sessions of M = 10 spend 30


@pytest.mark.parametrize(("rollout", "k", "unsup"), [(400, 2000, 2000), (400, 500, 2000), (400, 500, 0), (300, 700, 1000)])
def test_prefppo_sessions_are_those_of_the_rule_at_least_k_since_the_last_one(tmp_path, rollout, k, unsup) -> None:
    """PrefPPO's former rule (the first session after the rollout reaching ``unsup_steps``,
    then at the first boundary at least K after the last one) equals the learner's schedule
    with ``feedback_schedule``'s first step and K rounded up to whole rollouts."""
    first = max(1, -(-unsup // rollout)) * rollout
    every = -(-k // rollout) * rollout
    learner = make_learner(tmp_path, first=first, every=every, feedback=40)
    expected, last, used = [], None, 0
    for step in range(rollout, 40 * rollout, rollout):  # the boundaries: after each rollout
        if used < 40 and (step >= unsup if last is None else step - last >= k):
            expected.append(step)
            last, used = step, used + 10
    assert len(expected) == 4
    assert session_steps(learner, check_every=rollout, steps=40 * rollout) == expected


def test_training_reward_is_r_hat_plus_the_decayed_weight_times_the_ensemble_std(tmp_path) -> None:
    bonus = RuneBonus(RuneConfig(beta0=0.5, decay=0.01))
    learner = make_learner(tmp_path, bonus=bonus)
    obs, actions = np.random.default_rng(1).normal(size=(7, OBS)).astype(np.float32), np.zeros((7, ACT), np.float32)
    members = learner.reward_model.predict_members(obs, actions)
    rewards, bonuses = learner.score(obs, actions)
    np.testing.assert_allclose(rewards, members.mean(0), rtol=1e-6)
    np.testing.assert_allclose(bonuses, members.std(0), rtol=1e-5)
    expected = members.mean(0) + np.float32(0.5 * 0.99**30) * members.std(0)
    np.testing.assert_allclose(learner.training_reward(obs, actions, step=30), expected, rtol=1e-5)
    plain = make_learner(tmp_path / "plain")
    assert plain.score(obs, actions)[1] is None
    np.testing.assert_array_equal(plain.training_reward(obs, actions, step=30), plain.reward_model.predict(obs, actions))


def test_its_checkpoint_part_has_the_keys_checkpoints_always_had(tmp_path) -> None:
    learner = make_learner(tmp_path)
    saved = learner.state_dict()
    assert list(saved) == ["hooks", "preference_queries", "entropy", "reward_model", "reward_trainer", "teacher"]
    other = make_learner(tmp_path / "other")
    with torch.no_grad():
        for parameter in other.reward_model.parameters():
            parameter.add_(1.0)
    other.load_state_dict(saved)
    obs, actions = np.ones((2, OBS), np.float32), np.ones((2, ACT), np.float32)
    np.testing.assert_array_equal(other.reward_model.predict(obs, actions), learner.reward_model.predict(obs, actions))
