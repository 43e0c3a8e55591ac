"""MRN's bilevel step as a component and in the PEBBLE loop: it steps the reward ensemble's
optimiser on the outer loss (bootstrapping through time-limit truncation, unlike MRN's code),
leaves the critic to the SAC update that follows, and the buffer is relabelled after it."""

import dataclasses

import numpy as np
import torch

from reedrl.agents.sac import SACAgent, SACConfig
from reedrl.algorithms.config import PebbleConfig
from reedrl.algorithms.mrn import BilevelUpdate, MRNConfig, outer_loss
from reedrl.algorithms.pebble import PebbleLoop
from reedrl.algorithms.preference import PreferenceLearner
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.segments import SegmentPairs, Segments
from reedrl.data.transitions import TransitionBatch
from reedrl.rewards import PreferenceRewardTrainer, RewardEnsemble, RewardModelConfig
from reedrl.runs.presets import resolve_config
from reedrl.runs.train import new_run, train
from reedrl.teachers.synthetic import SyntheticTeacher

OBS, ACT, L = 3, 2, 4


def parts(seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    sac = SACConfig(hidden_units=16, hidden_layers=1, critic_lr=0.05)
    agent = SACAgent(OBS, ACT, sac, generator=torch.Generator().manual_seed(seed))
    reward_config = RewardModelConfig(hidden_units=16)
    model = RewardEnsemble(OBS, ACT, reward_config, "cpu", torch.Generator().manual_seed(seed + 1))
    trainer = PreferenceRewardTrainer(model, reward_config, np.random.default_rng(seed))
    preferences = PreferenceDataset.in_memory(OBS, ACT, L)
    rng = np.random.default_rng(seed)

    def segments(n: int) -> Segments:
        return Segments(rng.normal(size=(n, L, OBS)).astype(np.float32), rng.uniform(-1, 1, (n, L, ACT)).astype(np.float32),
                        np.zeros((n, L), np.float32), np.zeros(n, np.int64))

    preferences.append(SegmentPairs(segments(6), segments(6)), np.array([1, 0, 0.5, 1, 0, 1], np.float32), 0, 0, "oracle")
    batch = TransitionBatch(torch.randn(8, OBS, generator=g), torch.rand(8, ACT, generator=g) * 2 - 1, torch.zeros(8, 1),
                            torch.randn(8, OBS, generator=g), torch.ones(8, 1))  # no terminal: truncation only
    with torch.no_grad():
        batch = dataclasses.replace(batch, rewards=model.members_forward(batch.obs, batch.actions).mean(0).unsqueeze(-1))
    schedule = PebbleConfig(num_seed_steps=10, num_unsup_steps=10, feedback=20, queries_per_session=6)
    update = BilevelUpdate(MRNConfig(num_meta_steps=5), schedule, sac, model, trainer, preferences)
    return agent, model, trainer, preferences, batch, update


def expected_loss(agent, model, preferences, batch, generator_state, not_done):
    """outer_loss by hand: the same a' draw, r_hat with its graph, the 6 latest pairs."""
    generator = torch.Generator().set_state(generator_state)
    with torch.no_grad():
        next_actions, log_prob = agent.actor.sample(batch.next_obs, generator)
        target_q = agent.critic_target(torch.cat([batch.next_obs, next_actions], -1)).amin(0)
        target_v = target_q - agent.log_alpha.exp() * log_prob
    obs_1, act_1, obs_2, act_2, labels = preferences.latest_labelled(6)
    rewards = model.members_forward(batch.obs, batch.actions).mean(0).unsqueeze(-1)
    return outer_loss(agent.critic, agent.config.critic_lr, batch.obs, batch.actions, rewards, not_done, target_v,
                      torch.as_tensor(obs_1[:, 0]), torch.as_tensor(act_1[:, 0]), torch.as_tensor(obs_2[:, 0]),
                      torch.as_tensor(act_2[:, 0]), torch.as_tensor(labels), 0.1, agent.config.discount).detach()


def test_bilevel_update_steps_the_reward_through_the_truncation_bootstrap() -> None:
    agent, model, trainer, preferences, batch, update = parts()
    state = agent.generator.get_state()
    bootstrapped = expected_loss(agent, model, preferences, batch, state, batch.not_terminated)
    as_mrn_code = expected_loss(agent, model, preferences, batch, state, torch.zeros_like(batch.not_terminated))
    critic = {k: v.clone() for k, v in agent.critic.state_dict().items()}
    reward_before = [p.detach().clone() for p in model.parameters()]

    metrics, moved = update.update(agent, batch)

    # The fault fixed: MRN's inner target uses not_done (0 at the time limit); ours bootstraps there.
    assert abs(metrics["mrn/outer_loss"] - bootstrapped.item()) < 1e-6
    assert abs(metrics["mrn/outer_loss"] - as_mrn_code.item()) > 1e-4
    assert metrics["mrn/outer_pairs"] == 6
    for k, v in agent.critic.state_dict().items():
        torch.testing.assert_close(v, critic[k], rtol=0, atol=0)  # the critic is the SAC update's business
    assert any(not torch.equal(a, b) for a, b in zip(model.parameters(), reward_before, strict=True))
    assert trainer.optimizer.state  # the ensemble's own Adam took the step
    with torch.no_grad():
        now = model.members_forward(batch.obs, batch.actions).mean(0).unsqueeze(-1)
    torch.testing.assert_close(moved.rewards, now)  # the batch SAC trains on next carries the new r_hat


def test_a_bonus_in_the_batch_reward_is_kept_and_not_differentiated() -> None:
    agent, model, _, preferences, batch, update = parts(1)
    with_bonus = dataclasses.replace(batch, rewards=batch.rewards + 0.7)  # RUNE's weighted std
    state = agent.generator.get_state()
    generator = torch.Generator().set_state(state)
    with torch.no_grad():
        next_actions, log_prob = agent.actor.sample(batch.next_obs, generator)
        target_v = agent.critic_target(torch.cat([batch.next_obs, next_actions], -1)).amin(0) - agent.log_alpha.exp() * log_prob
    obs_1, act_1, obs_2, act_2, labels = preferences.latest_labelled(6)
    expected = outer_loss(agent.critic, agent.config.critic_lr, batch.obs, batch.actions, with_bonus.rewards, batch.not_terminated,
                          target_v, torch.as_tensor(obs_1[:, 0]), torch.as_tensor(act_1[:, 0]), torch.as_tensor(obs_2[:, 0]),
                          torch.as_tensor(act_2[:, 0]), torch.as_tensor(labels), 0.1, agent.config.discount).detach()
    metrics, moved = update.update(agent, with_bonus)
    assert abs(metrics["mrn/outer_loss"] - expected.item()) < 1e-6
    with torch.no_grad():
        now = model.members_forward(batch.obs, batch.actions).mean(0).unsqueeze(-1)
    torch.testing.assert_close(moved.rewards, now + 0.7)


def test_loop_runs_bilevel_steps_on_mrns_schedule_then_relabels(tmp_path, monkeypatch) -> None:
    overrides = {"reward_trainer": "mrn", "mrn.num_meta_steps": 100, "steps": 1800, "threads": 1, "pebble.feedback": 20,
                 "pebble.queries_per_session": 10, "eval_episodes": 1, "checkpoint_every": 400}
    config = resolve_config("toy/point-reach", algo="pebble", overrides=overrides)
    meta_steps, relabels, sac_updates = [], [], []
    original_update, original_relabel = BilevelUpdate.update, PreferenceLearner.relabel

    def update(self, agent, batch):
        meta_steps.append(self_loop[0].state.step)
        metrics, moved = original_update(self, agent, batch)
        original_agent_update = agent.update

        def once(b, step, **kw):  # the next SAC update is on the returned batch
            sac_updates.append((step, torch.equal(b.obs, batch.obs), torch.equal(b.rewards, moved.rewards)))
            agent.update = original_agent_update
            return original_agent_update(b, step, **kw)

        agent.update = once
        return metrics, moved

    self_loop = []
    original_init = PebbleLoop.__init__

    def init(self, *args, **kwargs):
        original_init(self, *args, **kwargs)
        self_loop.append(self)

    monkeypatch.setattr(BilevelUpdate, "update", update)
    monkeypatch.setattr(PebbleLoop, "__init__", init)
    monkeypatch.setattr(PreferenceLearner, "relabel", lambda self, state, buffer: (relabels.append(state.step), original_relabel(self, state, buffer))[1])
    summary = train(new_run(config, tmp_path), progress=False)
    assert summary["feedback_used"] == 20  # sessions at 1000 and 1500
    # step > 1000 (the reset step is not one), every 100, while feedback remains: none after 1500's session
    assert meta_steps == [1100, 1200, 1300, 1400]
    assert sac_updates == [(s, True, True) for s in meta_steps]
    assert relabels == [1000, 1100, 1200, 1300, 1400, 1500]


def test_a_bilevel_step_with_no_labelled_pair_falls_back_to_the_plain_sac_update(tmp_path, monkeypatch) -> None:
    # A teacher that skips every query, MRN's schedule otherwise as in the test above.
    overrides = {"reward_trainer": "mrn", "mrn.num_meta_steps": 100, "steps": 1800, "threads": 1, "pebble.feedback": 20,
                 "pebble.queries_per_session": 10, "eval_episodes": 1, "checkpoint_every": 400}
    config = resolve_config("toy/point-reach", algo="pebble", overrides=overrides)
    loops, sac_updates, relabels, bilevel_calls = [], [], [], []
    original_init, original_relabel, original_agent_update = PebbleLoop.__init__, PreferenceLearner.relabel, SACAgent.update

    def init(self, *args, **kwargs):
        original_init(self, *args, **kwargs)
        loops.append(self)

    def agent_update(self, b, step, **kw):  # keyed by the loop's step: the reset updates pass their own index
        sac_updates.append((loops[0].state.step, kw.get("return_metrics")))
        return original_agent_update(self, b, step, **kw)

    monkeypatch.setattr(SyntheticTeacher, "label", lambda self, r1, r2: np.full(len(r1), np.nan))
    monkeypatch.setattr(PebbleLoop, "__init__", init)
    monkeypatch.setattr(SACAgent, "update", agent_update)
    monkeypatch.setattr(PreferenceLearner, "relabel", lambda self, state, buffer: (relabels.append(state.step), original_relabel(self, state, buffer))[1])
    original_bilevel = BilevelUpdate.update
    monkeypatch.setattr(BilevelUpdate, "update", lambda self, a, b: (bilevel_calls.append(loops[0].state.step), original_bilevel(self, a, b))[1])

    summary = train(new_run(config, tmp_path), progress=False)  # raised "labels must be (P,) with P >= 1" at 1100

    assert summary["feedback_used"] == 20 and loops[0].state.feedback_labelled == 0
    assert bilevel_calls == []
    # 1100..1400 would be bilevel steps: each takes one plain SAC update, unlogged (1000 apart), and no relabel.
    for step in (1100, 1200, 1300, 1400):
        assert [kw for s, kw in sac_updates if s == step] == [False]
    assert relabels == [1000, 1500]  # the sessions' relabels only

    # Component: a log holding only skipped (nan) queries leaves no pair for the outer loss,
    # so no step is a bilevel one, though the schedule and the feedback left would make step 25 one.
    _, model, trainer, _, _, update = parts()
    skipped_only = PreferenceDataset.in_memory(OBS, ACT, L)
    rng = np.random.default_rng(0)
    segments = Segments(rng.normal(size=(6, L, OBS)).astype(np.float32), rng.uniform(-1, 1, (6, L, ACT)).astype(np.float32),
                        np.zeros((6, L), np.float32), np.zeros(6, np.int64))
    skipped_only.append(SegmentPairs(segments, segments), np.full(6, np.nan, np.float32), 0, 0, "oracle")
    assert update.due(25, 6)  # one labelled pair or more: due on the schedule
    empty = BilevelUpdate(MRNConfig(num_meta_steps=5), update.schedule, update.sac, model, trainer, skipped_only)
    assert not empty.due(25, 6)
    skipped_only.append(SegmentPairs(segments.subset(np.arange(1)), segments.subset(np.arange(1))), np.ones(1, np.float32), 25, 1, "oracle")
    assert empty.due(25, 7)  # the first labelled pair makes the schedule's steps bilevel again
