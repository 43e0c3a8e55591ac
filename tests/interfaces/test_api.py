"""The Python API (reedrl.train / Run / load_reward / LearnedReward) and your own environments
end to end (issue 27, items 3 and 4)."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import reedrl
from reedrl.errors import ConfigError, RunDirectoryError
from tests.conftest import TINY, run_cli, run_cli_dying_after_checkpoint

# TINY's schedule as the API's overrides (what --set gives the CLI).
TINY_OVERRIDES = {key: value for key, _, value in (TINY[i + 1].partition("=") for i in range(0, len(TINY), 2))}
TINY_OVERRIDES = {key: json.loads(value) if value[0].isdigit() else value for key, value in TINY_OVERRIDES.items()}

FACTORY_MODULE = '''
import gymnasium as gym
import numpy as np


class Reach(gym.Env):
    """A 3-D point reaching the origin; actions in [-0.5, 0.5]."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
    action_space = gym.spaces.Box(-0.5, 0.5, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-1, 1, 3).astype(np.float32)
        return self.x.copy(), {}

    def step(self, action):
        self.x = np.clip(self.x + np.asarray(action, np.float32), -2, 2).astype(np.float32)
        return self.x.copy(), -float(np.linalg.norm(self.x)), False, False, {}


def make_env(seed):
    assert isinstance(seed, int)
    return gym.wrappers.TimeLimit(Reach(), max_episode_steps=100)
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A package outside src/ with an env factory, importable here and by CLI subprocesses."""
    (tmp_path / "mymod.py").write_text(FACTORY_MODULE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PYTHONPATH", f"{tmp_path}")
    return tmp_path


def test_configure_is_the_clis_config_path():
    args = ["--algo", "pebble", "--aux", "reed-contrastive", "--profile", "demo", "--feedback", "40",
            "--teacher", "mistake", "--seed", "3", "--set", "sac.actor_lr=0.002"]
    done = run_cli("train", "walker-walk", *args, "--print-config")
    assert done.returncode == 0, done.stderr
    config = reedrl.configure("walker-walk", algo="pebble", aux="reed-contrastive", profile="demo", feedback=40,
                              teacher="mistake", seed=3, overrides={"sac.actor_lr": 0.002})
    assert json.loads(done.stdout) == json.loads(config.to_json())


def test_api_refuses_unknown_and_ignored_options_in_one_line():
    with pytest.raises(ConfigError, match=r"unknown option 'feedbak'; valid options: bonus, device, feedback"):
        reedrl.configure("walker-walk", feedbak=100)
    with pytest.raises(ConfigError, match=r"teacher: algo=sac trains on the ground-truth reward .* use algo=pebble"):
        reedrl.configure("walker-walk", algo="sac", teacher="mistake")


def test_cli_trains_a_gymnasium_id_to_the_end(tmp_path):
    done = run_cli("train", "gym/Hopper-v5", "--profile", "demo", "--steps", "1000", "--out", str(tmp_path),
                   "--name", "hopper", "--no-progress", *TINY)
    assert done.returncode == 0, done.stderr
    run = reedrl.Run(tmp_path / "hopper")
    assert run.config.task == "gym/Hopper-v5" and run.config.env_kwargs == {"terminate_when_unhealthy": False}
    assert run.summary["steps"] == 1000 and run.summary["feedback_used"] == 30
    assert [row["step"] for row in run.evaluations] == [300, 600, 900, 1000]


def test_a_user_factory_trains_through_the_cli_and_the_api_alike(tmp_path, user_module):
    done = run_cli("train", "mymod:make_env", "--profile", "demo", "--steps", "1000", "--out", str(tmp_path),
                   "--name", "cli", "--no-progress", *TINY)
    assert done.returncode == 0, done.stderr
    run = reedrl.train("mymod:make_env", profile="demo", steps=1000, out=tmp_path, name="api", overrides=TINY_OVERRIDES)
    cli = reedrl.Run(tmp_path / "cli")
    assert run.config == cli.config and run.config.task == "factory/mymod:make_env"
    assert run.config.episode_length == 100  # TINY's; the factory's TimeLimit is 100 too
    # The same run both ways: every evaluation equal (wall times aside).
    def rows(r):
        return [json.dumps({k: v for k, v in row.items() if k != "wall_time"}) for row in r.evaluations]  # NaN == NaN

    assert rows(run) == rows(cli)
    steps, returns = run.curve
    assert steps.tolist() == [300, 600, 900, 1000] and np.isfinite(returns).all()
    assert run.summary["final_eval_return"] == pytest.approx(returns[-1])
    # The factory's own env acts in [-0.5, 0.5]; LearnedReward scores its actions in the [-1, 1]
    # the reward was learned in, as a reedrl env of the task does unscaled.
    import mymod

    raw = reedrl.wrappers.LearnedReward(mymod.make_env(seed=0), run.path)
    ours = reedrl.wrappers.LearnedReward(reedrl.make_env("mymod:make_env", seed=0), run.path)
    obs, _ = raw.reset(seed=4)
    assert np.array_equal(obs, ours.reset(seed=4)[0])
    r_raw = raw.step(np.array([0.25, -0.5, 0.0], np.float32))[1]
    r_ours = ours.step(np.array([0.5, -1.0, 0.0], np.float32))[1]
    assert r_raw == pytest.approx(r_ours) == pytest.approx(run.reward()(obs, np.array([0.5, -1.0, 0.0])))


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("hopper")
    return reedrl.train("gym/Hopper-v5", profile="demo", steps=1000, out=out, name="run", overrides=TINY_OVERRIDES)


def test_load_reward_is_the_runs_final_reward_model(hopper_run):
    r_hat = reedrl.load_reward(hopper_run.path)
    assert (r_hat.obs_dim, r_hat.act_dim, r_hat.task) == (11, 3, "gym/Hopper-v5")
    rng = np.random.default_rng(0)
    obs, actions = rng.normal(size=(7, 11)).astype(np.float32), rng.uniform(-1, 1, (7, 3)).astype(np.float32)
    rewards = r_hat(obs, actions)
    assert rewards.shape == (7,) and rewards.dtype == np.float32 and np.ptp(rewards) > 0
    assert r_hat(obs[2], actions[2]) == pytest.approx(float(rewards[2]))
    # the ensemble mean of the saved members, computed here by hand
    payload = torch.load(hopper_run.path / "reward_model.pt", weights_only=False)
    members = r_hat.model.predict_members(obs, actions)
    np.testing.assert_allclose(members.mean(axis=0), rewards, rtol=1e-6)
    assert payload["obs_dim"] == 11
    with pytest.raises(ValueError, match=r"takes obs \(N, 11\) and actions \(N, 3\)"):
        r_hat(obs[:, :5], actions)


def test_sb3_sac_trains_on_the_learned_reward(hopper_run):
    sb3 = pytest.importorskip("stable_baselines3")
    env = reedrl.wrappers.LearnedReward(gym.make("Hopper-v5"), hopper_run.path)
    model = sb3.SAC("MlpPolicy", env, learning_starts=200, batch_size=64, seed=0, device="cpu",
                    policy_kwargs={"net_arch": [32, 32]})
    model.learn(1000)
    buffer = model.replay_buffer
    assert buffer.pos == 1000
    obs, actions, rewards = buffer.observations[:1000, 0], buffer.actions[:1000, 0], buffer.rewards[:1000, 0]
    # Every reward SAC trained on is r_hat(s_t, a_t), none the env's own.
    np.testing.assert_allclose(rewards, reedrl.load_reward(hopper_run.path)(obs, actions), rtol=1e-5, atol=1e-6)


def test_learned_reward_keeps_the_env_reward_and_checks_sizes(hopper_run):
    env = reedrl.wrappers.LearnedReward(gym.make("Hopper-v5"), hopper_run.path)
    obs, _ = env.reset(seed=0)
    action = np.array([0.3, -0.2, 0.9], np.float32)
    _, reward, _, _, info = env.step(action)
    assert reward == pytest.approx(env.reward_fn(obs, action)) and "env_reward" in info
    assert reward != pytest.approx(info["env_reward"])
    with pytest.raises(ConfigError, match=r"the env has \(obs, action\) sizes \(3, 1\), the reward of gym/Hopper-v5"):
        reedrl.wrappers.LearnedReward(gym.make("Pendulum-v1"), hopper_run.path)


def test_load_reward_of_a_run_still_training_reads_its_latest_checkpoint(tmp_path):
    killed = run_cli_dying_after_checkpoint(
        2000, "train", "point-reach", "--out", str(tmp_path), "--name", "run", "--no-progress", "--set", "threads=1")
    assert killed.returncode == -9, killed.stderr
    run = reedrl.Run(tmp_path / "run")
    assert not run.finished and not (run.path / "reward_model.pt").exists()
    r_hat = reedrl.load_reward(run.path)
    state = torch.load(run.path / "checkpoints" / "ckpt-000002000" / "state.pt", weights_only=False)["reward_model"]
    assert all(torch.equal(state[key], value) for key, value in r_hat.model.state_dict().items())
    with pytest.raises(RunDirectoryError, match="has not finished"):
        _ = run.summary


def test_load_reward_of_a_run_that_learned_none_is_one_line(tmp_path):
    done = run_cli("train", "point-reach", "--algo", "sac", "--steps", "1000", "--out", str(tmp_path), "--name", "sac",
                   "--no-progress", "--set", "threads=1")
    assert done.returncode == 0, done.stderr
    with pytest.raises(RunDirectoryError, match="algo=sac trained on a fixed reward and learned none"):
        reedrl.load_reward(tmp_path / "sac")
    with pytest.raises(RunDirectoryError, match="not a reedrl run directory"):
        reedrl.load_reward(tmp_path)


def test_a_run_directory_written_before_env_kwargs_existed_resumes(tmp_path):
    killed = run_cli_dying_after_checkpoint(
        2000, "train", "point-reach", "--out", str(tmp_path), "--name", "run", "--no-progress", "--set", "threads=1")
    assert killed.returncode == -9, killed.stderr
    config_path = tmp_path / "run" / "config.json"
    meta = json.loads(config_path.read_text())
    del meta["config"]["env_kwargs"]  # as reedrl wrote it until issue 27
    config_path.write_text(json.dumps(meta, indent=2))
    run = reedrl.resume(tmp_path / "run")
    assert run.finished and run.summary["steps"] == 4000 and run.config.env_kwargs == {}
