"""ShardedVectorEnv against gymnasium's SyncVectorEnv over the same envs."""

import functools

import gymnasium as gym
import numpy as np
import pytest

from reedrl.envs import make_env
from reedrl.envs.sharded import ShardedVectorEnv, _merge_infos


def _fns(task: str, n: int, episode_length: int):
    return [functools.partial(make_env, task, seed=i, episode_length=episode_length) for i in range(n)]


@pytest.mark.parametrize("task", ["walker-walk", "toy/point-reach"])
def test_sharded_steps_exactly_as_sync(task):
    n, length = 5, 7
    sync = gym.vector.SyncVectorEnv(_fns(task, n, length), autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    sharded = ShardedVectorEnv(_fns(task, n, length), num_workers=2)
    try:
        assert sharded.single_action_space == sync.single_action_space
        assert sharded.single_observation_space == sync.single_observation_space
        seeds = list(range(100, 100 + n))
        obs_a, _ = sync.reset(seed=seeds)
        obs_b, _ = sharded.reset(seed=seeds)
        np.testing.assert_array_equal(obs_a, obs_b)
        rng = np.random.default_rng(0)
        resets = 0
        for t in range(20):
            actions = rng.uniform(-1, 1, (n, *sync.single_action_space.shape)).astype(np.float32)
            a = sync.step(actions)
            b = sharded.step(actions)
            for x, y in zip(a[:4], b[:4], strict=True):
                np.testing.assert_array_equal(x, y)
            done = a[2] | a[3]
            if done.any():  # the loop's seeded masked reset
                resets += 1
                seeds = [1000 * t + i for i in range(n)]
                obs_a, _ = sync.reset(seed=seeds, options={"reset_mask": done})
                obs_b, _ = sharded.reset(seed=seeds, options={"reset_mask": done})
                np.testing.assert_array_equal(obs_a[done], obs_b[done])
        assert resets >= 2  # episodes of 7 steps: masked resets were exercised
    finally:
        sync.close()
        sharded.close()


def test_infos_merge_with_masks():
    merged = _merge_infos([{"success": np.array([1.0, 0.0]), "_success": np.array([True, True])}, {}], [2, 3])
    np.testing.assert_array_equal(merged["success"], [1.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(merged["_success"], [True, True, False, False, False])


def test_a_failing_env_is_reported_with_its_traceback():
    with pytest.raises(RuntimeError, match="no such env"):
        ShardedVectorEnv([functools.partial(_raise, "no such env")] * 2, num_workers=2)


def _raise(message: str):
    raise ValueError(message)
