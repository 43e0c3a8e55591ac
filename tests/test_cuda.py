"""The same code on CUDA: results match the CPU, learning still learns, a whole run trains and resumes.

Skipped without a GPU (CI has none). On a GPU machine: ``pytest tests/test_cuda.py`` or
``bash scripts/gpu-check.sh`` (these tests plus the throughput benchmark on the GPU).
``REEDRL_TEST_DEVICE=cpu`` runs them on the CPU (to check the tests themselves).
"""

import json
import os

import numpy as np
import pytest
import torch

from reedrl.agents import SACAgent, SACConfig, knn_distance
from reedrl.algorithms.hooks import SessionContext
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.replay import ReplayBuffer
from reedrl.data.transitions import TransitionBatch
from reedrl.reed.config import REEDConfig
from reedrl.reed.task import REEDHook
from reedrl.rewards import PreferenceRewardTrainer, RewardEnsemble, RewardModelConfig
from tests.agents.test_state_entropy import brute_force
from tests.conftest import kill_once_labelled, run_cli, start_cli
from tests.rewards.test_trainer import ACT as PROBLEM_ACT
from tests.rewards.test_trainer import OBS as PROBLEM_OBS
from tests.rewards.test_trainer import _problem as linear_preferences

CUDA = torch.device(os.environ.get("REEDRL_TEST_DEVICE", "cuda"))
pytestmark = pytest.mark.skipif(CUDA.type == "cuda" and not torch.cuda.is_available(), reason="needs a CUDA device")
OBS, ACT = 6, 2


def twin(obs_shape, config: RewardModelConfig) -> tuple[RewardEnsemble, RewardEnsemble]:
    cpu = RewardEnsemble(obs_shape, ACT, config, "cpu", torch.Generator().manual_seed(0))
    gpu = RewardEnsemble(obs_shape, ACT, config, CUDA, torch.Generator(device=CUDA).manual_seed(0))
    gpu.load_state_dict(cpu.state_dict())
    return cpu, gpu


@pytest.mark.parametrize("network", ["base", "saf"])
def test_state_reward_predicts_on_cuda_as_on_cpu(network):
    cpu, gpu = twin(OBS, RewardModelConfig(network=network, hidden_units=64, predict_chunk_size=100))
    rng = np.random.default_rng(1)
    obs = rng.standard_normal((1000, OBS), dtype=np.float32)
    actions = rng.uniform(-1, 1, (1000, ACT)).astype(np.float32)
    np.testing.assert_allclose(gpu.predict_members(obs, actions), cpu.predict_members(obs, actions), atol=1e-4)


def test_pixel_reward_predicts_on_cuda_as_on_cpu():
    config = RewardModelConfig(obs="pixels", network="saf", hidden_units=16, state_embed_size=6,
                               action_embed_size=3, image_channels=4)
    torch.backends.cudnn.allow_tf32 = False  # compare fp32 with fp32
    cpu, gpu = twin((3, 50, 50), config)
    rng = np.random.default_rng(2)
    frames = rng.integers(0, 256, size=(20, 3, 50, 50), dtype=np.uint8)
    actions = rng.uniform(-1, 1, (20, ACT)).astype(np.float32)
    np.testing.assert_allclose(gpu.predict(frames, actions), cpu.predict(frames, actions), atol=1e-4)


def test_reward_trainer_learns_on_cuda():
    config = RewardModelConfig(hidden_units=64, max_epochs=30)
    ensemble = RewardEnsemble(PROBLEM_OBS, PROBLEM_ACT, config, CUDA, torch.Generator(device=CUDA).manual_seed(0))
    trainer = PreferenceRewardTrainer(ensemble, config, np.random.default_rng(0))
    trainer.train(*linear_preferences(300, seed=1), batch_size=16)
    assert trainer.evaluate_accuracy(*linear_preferences(500, seed=2)) > 0.9


def test_state_entropy_on_cuda_matches_brute_force():
    rng = np.random.default_rng(4)
    states = rng.normal(size=(3000, 5)).astype(np.float32)
    queries = rng.normal(size=(64, 5)).astype(np.float32)
    got = knn_distance(torch.from_numpy(queries).to(CUDA), torch.from_numpy(states).to(CUDA), 6, 1024, 16)
    np.testing.assert_allclose(got.cpu().numpy(), brute_force(queries, states, 6), rtol=1e-4, atol=1e-4)


def test_sac_learns_a_bandit_on_cuda():
    # Constant observation, reward -(a - 0.5)^2, no bootstrapping: the greedy action is 0.5.
    config = SACConfig(hidden_units=64, hidden_layers=2, batch_size=128, actor_lr=3e-3, critic_lr=3e-3, alpha_lr=3e-3)
    agent = SACAgent(1, 1, config, device=CUDA, generator=torch.Generator(device=CUDA).manual_seed(0))
    data = torch.Generator(device=CUDA).manual_seed(1)
    obs = torch.ones(128, 1, device=CUDA)
    for step in range(1, 301):
        actions = torch.rand(128, 1, generator=data, device=CUDA) * 2 - 1
        batch = TransitionBatch(obs, actions, -((actions - 0.5) ** 2), obs, torch.zeros(128, 1, device=CUDA))
        agent.update(batch, step, return_metrics=False)
    assert agent.act(np.ones(1), deterministic=True)[0] == pytest.approx(0.5, abs=0.05)


@pytest.mark.parametrize("objective", ["distillation", "contrastive"])
def test_reed_epoch_lowers_its_loss_on_cuda(objective):
    rng = np.random.default_rng(5)
    buffer = ReplayBuffer(OBS, ACT, 2000)
    state = np.zeros(OBS, np.float32)
    for i in range(2000):  # linear dynamics: the next state is predictable from (s, a)
        action = rng.uniform(-1, 1, ACT).astype(np.float32)
        next_state = (0.9 * state + 0.1 * np.concatenate([action, action, action])).astype(np.float32)
        buffer.add(state, action, 0.0, 0.0, next_state, False, i % 200 == 199)
        state = np.zeros(OBS, np.float32) if i % 200 == 199 else next_state
    model = RewardEnsemble(OBS, ACT, RewardModelConfig(network="saf", hidden_units=64), CUDA,
                           torch.Generator(device=CUDA).manual_seed(0))
    hook = REEDHook(REEDConfig(epochs=1, batch_size=64, optimizer="adam", lr=1e-3), objective, model,
                    torch.Generator(device=CUDA).manual_seed(1))
    context = SessionContext(0, 0, buffer, model, PreferenceDataset.in_memory(OBS, ACT, 10), rng)
    first = hook.before_reward_update(context)
    for _ in range(4):
        last = hook.before_reward_update(context)
    key = next(k for k in first if k.endswith("holdout_loss"))
    assert last[key] < first[key], (first, last)


@pytest.mark.parametrize("objective", ["distillation", "contrastive"])
@pytest.mark.parametrize("optimizer", ["sgd", "adam"])
def test_hand_written_spr_step_on_cuda_matches_cpu(objective, optimizer):
    """reed.gradient=analytic (the default) on the GPU: the same losses and weights as on the CPU."""
    config = RewardModelConfig(network="saf", hidden_units=64)
    hooks = []
    for model in twin(OBS, config):
        hook = REEDHook(REEDConfig(optimizer=optimizer), objective, model, torch.Generator(device=model.device).manual_seed(1))
        assert hook.analytic is not None
        hooks.append(hook)
    hooks[1].heads.load_state_dict(hooks[0].heads.state_dict())
    generator = torch.Generator().manual_seed(2)
    for _ in range(5):
        batch = (torch.randn(12, OBS, generator=generator), torch.rand(12, ACT, generator=generator) * 2 - 1,
                 torch.randn(12, OBS, generator=generator))
        losses = [float(hook.analytic.step(*(x.to(hook.device) for x in batch))) for hook in hooks]
        assert losses[1] == pytest.approx(losses[0], rel=1e-4, abs=1e-4)
    for cpu_param, gpu_param in zip(hooks[0].network.parameters(), hooks[1].network.parameters(), strict=True):
        torch.testing.assert_close(gpu_param.cpu(), cpu_param, rtol=1e-3, atol=1e-4)


def test_cli_run_on_cuda_trains_and_resumes_after_sigkill(tmp_path):
    run = tmp_path / "gpu"
    args = ["train", "toy/point-reach", "--algo", "pebble", "--aux", "reed-contrastive", "--device", str(CUDA),
            "--seed", "0", "--out", str(tmp_path), "--name", "gpu", "--no-progress"]
    kill_once_labelled(start_cli(*args), run, queries=2 * 20, timeout=300)  # after two sessions' labels
    assert not (run / "summary.json").exists()
    labelled = PreferenceDataset.open(run / "preferences.log").num_queries
    resumed = run_cli("train", "--resume", str(run), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    summary = json.loads((run / "summary.json").read_text())
    config = json.loads((run / "config.json").read_text())["config"]
    assert summary["device"].startswith("cuda" if CUDA.type == "cuda" else "cpu")
    assert summary["steps"] == config["steps"]
    assert summary["feedback_used"] == config["pebble"]["feedback"] >= labelled
    assert PreferenceDataset.open(run / "preferences.log").num_queries == summary["feedback_used"]  # none asked twice
    assert summary["final_eval_return"] > -25  # a random policy scores below -25 (test_learning.py)
