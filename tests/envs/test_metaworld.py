import warnings

import numpy as np
import pytest

from reedrl.envs import make_env
from reedrl.envs.metaworld_tasks import make_metaworld_env

PAPER_TASKS = [
    "button-press",
    "sweep-into",
    "drawer-open",
    "drawer-close",
    "window-open",
    "door-open",
]


@pytest.fixture(scope="module")
def paper_envs():
    """Each paper task built once (MT1 goal generation makes a build take ~1 s)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # building must not warn
        return {name: make_env(name, seed=0) for name in PAPER_TASKS}


def _rollout(env, reset_seed, actions):
    obs, _ = env.reset(seed=reset_seed)
    observations, rewards, successes = [obs], [], []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        assert not terminated
        observations.append(obs)
        rewards.append(reward)
        successes.append(info["success"])
    return np.stack(observations), np.array(rewards), successes


@pytest.mark.parametrize("name", PAPER_TASKS)
def test_paper_task_spaces_and_info(paper_envs, name):
    env = paper_envs[name]
    assert (env.task_name, env.suite, env.episode_length) == (
        f"metaworld/{name}-v3",
        "metaworld",
        500,
    )
    assert env.observation_space.shape == (39,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (4,) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # stepping must not warn either
        obs, _ = env.reset(seed=0)
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        # MT1 goals are observable: the last 3 entries are the (nonzero) goal position.
        assert np.any(obs[-3:] != 0)
        for _ in range(5):
            obs, reward, terminated, truncated, info = env.step(
                rng.uniform(-1, 1, 4).astype(np.float32)
            )
            assert env.observation_space.contains(obs)
            assert type(reward) is float and 0.0 <= reward <= 10.0  # metaworld v2 reward range
            assert type(info["success"]) is float and info["success"] in (0.0, 1.0)
            assert (terminated, truncated) == (False, False)


def test_same_reset_seed_is_bit_identical_across_instances(paper_envs):
    actions = np.random.default_rng(0).uniform(-1, 1, (40, 4)).astype(np.float32)
    used = paper_envs["drawer-open"]
    _rollout(used, 3, actions)  # history that must not leak into the next episode
    obs_a, rew_a, _ = _rollout(used, 7, actions)
    obs_b, rew_b, _ = _rollout(make_env("metaworld/drawer-open-v3", seed=0), 7, actions)
    np.testing.assert_array_equal(obs_a, obs_b)
    np.testing.assert_array_equal(rew_a, rew_b)
    # The goal is fixed for the env's life, so a reset seed changes nothing in the state.
    obs_c, _, _ = _rollout(used, 8, actions[:1])
    np.testing.assert_array_equal(obs_a[0], obs_c[0])


def test_construction_seed_picks_the_goal_and_ignores_the_global_rng(paper_envs):
    np.random.seed(123)  # noqa: NPY002 - the point is that library code ignores it
    state = np.random.get_state()[1].copy()  # noqa: NPY002
    other = make_env("button-press", seed=1)
    assert np.array_equal(np.random.get_state()[1], state)  # noqa: NPY002 - MT1 restores it
    goal_0 = paper_envs["button-press"].reset(seed=0)[0][-3:]
    goal_1 = other.reset(seed=0)[0][-3:]
    assert not np.array_equal(goal_0, goal_1)


@pytest.mark.filterwarnings("ignore:Constant.s. may be too high")  # metaworld's policy module
def test_scripted_policy_reaches_success(paper_envs):
    """A solved episode reports success 1.0 (metaworld's own scripted button-press policy)."""
    from metaworld.policies import SawyerButtonPressV3Policy

    env, policy = paper_envs["button-press"], SawyerButtonPressV3Policy()
    obs, _ = env.reset(seed=0)
    successes = []
    for _ in range(env.episode_length):
        obs, _, _, truncated, info = env.step(policy.get_action(obs.astype(np.float64)))
        successes.append(info["success"])
        if truncated:
            break
    assert max(successes) == 1.0 and successes[0] == 0.0


def test_truncation_at_episode_length_override():
    env = make_env("window-open", seed=0, episode_length=3)
    assert env.episode_length == 3
    env.reset(seed=0)
    flags = [env.step(np.zeros(4, np.float32))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4, np.float32))


def test_episode_length_longer_than_metaworld_default_runs_to_the_end():
    env = make_env("door-open", seed=0, episode_length=520)
    env.reset(seed=0)
    truncated = [env.step(np.zeros(4, np.float32))[3] for _ in range(520)]
    assert truncated.index(True) == 519


def test_default_episode_truncates_at_500(paper_envs):
    env = paper_envs["sweep-into"]
    env.reset(seed=0)
    truncated = [env.step(np.zeros(4, np.float32))[3] for _ in range(500)]
    assert truncated.index(True) == 499


def test_goal_per_episode_follows_the_reset_seed():
    env_a = make_metaworld_env("button-press-v3", seed=0, goal_per_episode=True)
    env_b = make_metaworld_env("button-press-v3", seed=0, goal_per_episode=True)
    goal_a1, goal_a2 = env_a.reset(seed=1)[0][-3:], env_a.reset(seed=2)[0][-3:]
    goal_b1 = env_b.reset(seed=1)[0][-3:]
    np.testing.assert_array_equal(goal_a1, goal_b1)
    assert not np.array_equal(goal_a1, goal_a2)
    assert not np.array_equal(env_a.reset()[0][-3:], goal_a2)  # unseeded reset: a fresh goal
