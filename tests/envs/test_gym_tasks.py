"""Your own environment: gymnasium ids and factories as reedrl tasks (issue 27, item 3)."""

import gymnasium as gym
import numpy as np
import pytest

from reedrl.envs import canonical_task_name, make_env
from reedrl.envs.gym_tasks import GENERIC_EPISODE_LENGTH
from reedrl.errors import ConfigError, UnknownNameError
from reedrl.runs.presets import GENERIC_PRESET_SUITE, SUITE_DEFAULTS, resolve_config


class DictObsEnv(gym.Env):
    """A 2-D point whose observation is a Dict and whose action bounds are [0, 4]."""

    observation_space = gym.spaces.Dict({"b": gym.spaces.Box(-1, 1, (2,)), "a": gym.spaces.Box(-1, 1, (1,))})
    action_space = gym.spaces.Box(0.0, 4.0, (2,), np.float32)

    def __init__(self, scale: float = 1.0) -> None:
        self.scale, self.last_action = scale, None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return self._obs(), {}

    def step(self, action):
        self.last_action = np.asarray(action)
        return self._obs(), float(self.scale), False, False, {}

    def _obs(self):
        return {"a": np.array([self.scale], np.float32), "b": self.position}


def make_dict_env(scale: float = 1.0) -> gym.Env:
    return DictObsEnv(scale)


def make_discrete_env() -> gym.Env:
    return gym.make("CartPole-v1")


def make_not_an_env() -> int:
    return 3


@pytest.mark.parametrize(("name", "canonical"), [
    ("gym/Pendulum-v1", "gym/Pendulum-v1"),
    ("gymnasium/Pendulum-v1", "gym/Pendulum-v1"),
    ("Pendulum-v1", "gym/Pendulum-v1"),  # a bare registered id
    ("gym/Hopper-v5", "gym/Hopper-v5"),
    ("tests.envs.test_gym_tasks:make_dict_env", "factory/tests.envs.test_gym_tasks:make_dict_env"),
    ("factory/tests.envs.test_gym_tasks:make_dict_env", "factory/tests.envs.test_gym_tasks:make_dict_env"),
    ("walker-walk", "dmc/walker-walk"),  # the suites' own names first
])
def test_canonical_names(name, canonical):
    assert canonical_task_name(name) == canonical


@pytest.mark.parametrize(("name", "message"), [
    ("gym/Hoper-v5", "'Hoper-v5' is not a registered gymnasium id; did you mean Hopper-v5"),
    ("nosuchmodule.envs:make", "cannot import 'nosuchmodule.envs'"),
    ("tests.envs.test_gym_tasks:nothing", "has no 'nothing'"),
])
def test_unknown_names_are_one_line(name, message):
    with pytest.raises(ConfigError, match=message) as info:
        canonical_task_name(name)
    assert "\n" not in str(info.value)


def test_an_unknown_bare_name_still_lists_the_tasks_and_the_other_forms():
    with pytest.raises(UnknownNameError, match=r"; also gym/<gymnasium id> or a factory module:callable$"):
        canonical_task_name("Pendulum-v9")


def test_gym_task_flat_float32_obs_actions_in_unit_box_and_its_time_limit():
    env = make_env("gym/Pendulum-v1", seed=1)
    assert env.task_name == "gym/Pendulum-v1" and env.suite == "gym"
    assert env.episode_length == 200  # Pendulum's registration
    assert env.action_space.low.tolist() == [-1.0] and env.action_space.high.tolist() == [1.0]
    obs, _ = env.reset(seed=5)
    assert obs.dtype == np.float32 and obs.shape == (3,)
    # [-1, 1] maps onto Pendulum's [-2, 2] torque: a = 1 is the largest torque.
    torque = []
    for action in (1.0, 0.5):
        env.reset(seed=5)
        env.step(np.array([action], np.float32))
        torque.append(float(env.unwrapped.last_u))
    assert torque == pytest.approx([2.0, 1.0])
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
    assert steps == 199 and not terminated  # 1 step above, then to the limit


def test_episode_length_override_and_env_kwargs_reach_gymnasium():
    env = make_env("gym/Hopper-v5", seed=0, episode_length=30, env_kwargs={"terminate_when_unhealthy": False})
    assert env.episode_length == 30
    env.reset(seed=0)
    results = [env.step(np.ones(3, np.float32)) for _ in range(30)]
    assert not any(r[2] for r in results) and results[-1][3]  # no early end, truncated at 30
    with pytest.raises(ConfigError, match="env_kwargs for gym/Hopper-v5"):
        make_env("gym/Hopper-v5", seed=0, env_kwargs={"no_such_kwarg": 1})
    with pytest.raises(ConfigError, match="env_kwargs: dmc/walker-walk's suite takes none"):
        make_env("walker-walk", seed=0, env_kwargs={"x": 1})


def test_same_seed_same_episodes():
    def rollout():
        env = make_env("gym/Hopper-v5", seed=3, env_kwargs={"terminate_when_unhealthy": False})
        obs = [env.reset(seed=11)[0]]
        actions = np.random.default_rng(0).uniform(-1, 1, (20, 3)).astype(np.float32)
        obs += [env.step(a)[0] for a in actions]
        return np.stack(obs)

    np.testing.assert_array_equal(rollout(), rollout())


def test_factory_dict_obs_flattened_kwargs_passed_and_actions_rescaled():
    env = make_env("tests.envs.test_gym_tasks:make_dict_env", seed=0, env_kwargs={"scale": 3.0})
    assert env.suite == "factory" and env.episode_length == GENERIC_EPISODE_LENGTH  # the env states no limit
    obs, _ = env.reset()
    assert obs.shape == (3,) and obs[0] == 3.0  # Dict keys flattened in sorted order: a, then b
    env.step(np.array([-1.0, 1.0], np.float32))
    np.testing.assert_allclose(env.unwrapped.last_action, [0.0, 4.0])


@pytest.mark.parametrize(("factory", "message"), [
    ("make_discrete_env", "is not a 1-D Box; reedrl's SAC and PPO act in continuous spaces"),
    ("make_not_an_env", "the factory returned int, not a gymnasium.Env"),
])
def test_factories_that_cannot_be_tasks_are_one_line(factory, message):
    with pytest.raises(ConfigError, match=message):
        make_env(f"tests.envs.test_gym_tasks:{factory}", seed=0)


def test_generic_preset_is_the_dmc_rows_with_the_envs_own_time_limit():
    config = resolve_config("gym/Pendulum-v1")
    dmc = resolve_config("dmc/pendulum-swingup")
    assert GENERIC_PRESET_SUITE == "dmc"
    for key, value in SUITE_DEFAULTS["dmc"].items():
        group, _, field = key.rpartition(".")
        assert getattr(getattr(config, group) if group else config, field) == value, key
    assert config.reed == dmc.reed and config.sac == dmc.sac and config.reward == dmc.reward
    assert config.episode_length == 200 and config.env_kwargs == {}


def test_locomotion_tasks_run_without_early_termination_unless_asked():
    assert resolve_config("gym/Hopper-v5").env_kwargs == {"terminate_when_unhealthy": False}
    restored = resolve_config("gym/Hopper-v5", overrides={"env_kwargs.terminate_when_unhealthy": True})
    assert restored.env_kwargs == {"terminate_when_unhealthy": True}
    assert resolve_config("gym/HalfCheetah-v5").env_kwargs == {}  # it never terminates
