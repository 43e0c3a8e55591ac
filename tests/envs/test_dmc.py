import numpy as np
import pytest

from reedrl.envs import make_env
from reedrl.envs.dmc import EPISODE_LENGTH, _prime_quadruped_sensor_cache

# (task, obs dim, action dim) for the paper's DMC tasks: dm_control's observation specs.
PAPER_TASKS = [
    ("dmc/walker-walk", 24, 6),
    ("dmc/cheetah-run", 17, 6),
    ("dmc/quadruped-walk", 78, 12),
]


def _rollout(env, reset_seed, actions):
    obs, _ = env.reset(seed=reset_seed)
    observations, rewards = [obs], []
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        assert not terminated
        observations.append(obs)
        rewards.append(reward)
    return np.stack(observations), np.array(rewards)


@pytest.mark.parametrize(("name", "obs_dim", "act_dim"), PAPER_TASKS)
def test_paper_task_spaces(name, obs_dim, act_dim):
    env = make_env(name, seed=0)
    assert (env.task_name, env.suite, env.episode_length) == (name, "dmc", 1000)
    assert env.observation_space.shape == (obs_dim,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (act_dim,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (obs_dim,) and info == {}
    obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert obs.dtype == np.float32 and type(reward) is float
    assert (terminated, truncated) == (False, False)


@pytest.mark.parametrize("name", [task for task, _, _ in PAPER_TASKS])
def test_same_reset_seed_is_bit_identical_across_instances(name):
    actions = np.random.default_rng(0).uniform(-1, 1, (30, make_env(name, 0).action_space.shape[0]))
    used = make_env(name, seed=5)
    _rollout(used, 11, actions)  # history that must not leak into the next episode
    obs_a, rew_a = _rollout(used, 7, actions)
    obs_b, rew_b = _rollout(make_env(name, seed=9), 7, actions)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    obs_c, _ = _rollout(make_env(name, seed=9), 8, actions)
    assert not np.array_equal(obs_a[0], obs_c[0])  # the initial state is randomised


def test_unseeded_reset_continues_the_stream_and_construction_seed_starts_it():
    env_a, env_b = make_env("walker-walk", seed=3), make_env("walker-walk", seed=4)
    first_a, _ = env_a.reset()  # the construction seed starts the stream ...
    first_b, _ = env_b.reset(seed=3)  # ... exactly as reset(seed=3) does
    np.testing.assert_array_equal(first_a, first_b)
    second_a, _ = env_a.reset()
    second_b, _ = env_b.reset()
    np.testing.assert_array_equal(second_a, second_b)
    assert not np.array_equal(first_a, second_a)


def test_observation_and_reward_match_raw_dm_control():
    """Flattening follows the task's dict order; actions rescale onto the spec; reward is the
    task's own. Quadruped's spec is not [-1, 1] (some actuators reach 1.1)."""
    from dm_control import suite

    env = make_env("quadruped-walk", seed=0)
    raw = suite.load("quadruped", "walk", task_kwargs={"random": 0})
    _prime_quadruped_sensor_cache(raw.physics)  # dm_control 1.0.28 vs numpy >= 2.4
    spec = raw.action_spec()
    assert not np.all(spec.maximum == 1.0)
    obs, _ = env.reset(seed=2)
    raw.task.random.seed(2)
    time_step = raw.reset()
    rng = np.random.default_rng(1)
    for step in range(6):
        expected = np.concatenate([np.ravel(v) for v in time_step.observation.values()]).astype(
            np.float32
        )
        np.testing.assert_array_equal(obs, expected)
        if step == 5:
            break
        action = rng.uniform(-1, 1, spec.shape)
        obs, reward, *_ = env.step(action)
        center, half_width = (spec.maximum + spec.minimum) / 2, (spec.maximum - spec.minimum) / 2
        time_step = raw.step(center + half_width * action)
        assert reward == time_step.reward


def test_action_endpoints_map_to_spec_bounds():
    env = make_env("quadruped-walk", seed=0)
    spec = env.unwrapped.dmc_env.action_spec()
    ctrl = env.unwrapped.dmc_env.physics.data.ctrl
    env.reset(seed=0)
    for action, expected in [
        (1.0, spec.maximum),
        (-1.0, spec.minimum),
        (0.0, (spec.minimum + spec.maximum) / 2),
    ]:
        env.step(np.full(12, action, np.float32))
        np.testing.assert_allclose(ctrl, expected, rtol=1e-12)


def test_truncation_at_episode_length_override():
    env = make_env("cheetah-run", seed=0, episode_length=5)
    assert env.episode_length == 5
    env.reset(seed=0)
    flags = [env.step(np.zeros(6, np.float32))[2:4] for _ in range(5)]
    assert flags == [(False, False)] * 4 + [(False, True)]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, np.float32))
    env.reset()
    assert env.step(np.zeros(6, np.float32))[3] is False


def test_default_episode_is_1000_steps():
    assert EPISODE_LENGTH == 1000
    env = make_env("cheetah-run", seed=0)
    env.reset(seed=0)
    truncated = [env.step(np.zeros(6, np.float32))[3] for _ in range(1000)]
    assert truncated.index(True) == 999


def test_step_before_reset_and_wrong_action_shape_raise():
    env = make_env("walker-walk", seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(5, np.float32))


def test_global_numpy_rng_is_neither_used_nor_consulted():
    np.random.seed(1)  # noqa: NPY002 - the point is that library code ignores it
    state = np.random.get_state()[1].copy()  # noqa: NPY002
    obs_1, _ = make_env("walker-walk", seed=0).reset()
    assert np.array_equal(np.random.get_state()[1], state)  # noqa: NPY002
    np.random.seed(2)  # noqa: NPY002
    obs_2, _ = make_env("walker-walk", seed=0).reset()
    np.testing.assert_array_equal(obs_1, obs_2)
