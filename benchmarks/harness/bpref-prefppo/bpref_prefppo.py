"""Run B-Pref's own PrefPPO (rll-research/BPref ``train_PrefPPO.py`` on its Stable-Baselines3
fork, ``PPO_REWARD.learn(unsuper_flag=1)``) on DeepMind Control walker-walk on a CPU, at reedrl's
``--profile bpref --algo prefppo`` settings, and write its learning curve.

Run it through ``run.sh``, which extracts B-Pref's sources from its git dir into a temporary
folder and passes it as ``--bpref-src``. ``train_PrefPPO.py`` runs as its own ``__main__``
(``runpy``), with B-Pref's argparse flags in ``sys.argv``; its modules are imported unchanged.
What cannot work on this machine is replaced, in ``sys.modules``, before they are imported:

- ``gym`` (0.17-era API; not installable with today's python): ``Env``, ``Wrapper`` and the
  other wrapper bases, ``GoalEnv``, ``spaces.Box`` (seeded and sampled as gym 0.17 does),
  ``Discrete``/``MultiDiscrete``/``MultiBinary``/``Dict``/``Tuple`` (type checks only: the fork
  tests observation and action spaces with ``isinstance``), ``wrappers.TimeLimit``,
  ``envs.registration.EnvSpec``; ``gym.make`` and video recording refuse.
- ``dmc2gym``: an adapter with B-Pref's ``custom_dmc2gym`` behaviour for state observations
  (``suite.load(domain, task, task_kwargs={"random": seed})``, observation dict flattened in
  its key order, actions mapped from [-1, 1] to the action spec, ``frame_skip`` repeats, old
  gym API, in a 1000-step ``TimeLimit``).
- ``metaworld``, ``rlkit``, ``skimage``, ``mujoco_py``: imported by B-Pref's ``utils`` for
  other tasks only; stubs that raise if anything is called.
- device: ``reward_model.device = "cpu"`` (a module global, 'cuda' in B-Pref); PPO_REWARD's
  ``device="auto"`` is the CPU here.
- ``stable_baselines3/version.txt``: read by the fork's ``__init__`` but not in B-Pref's
  repository (its .gitignore keeps no *.txt out, the file was simply not committed); run.sh
  writes a placeholder into the temporary copy. It is not part of the algorithm.

Nothing of the algorithm is changed. The harness wraps a few methods of the built objects, each
wrapper calling the original: it records the feedback counters at each of B-Pref's own
``eval`` log lines, times the rollouts, updates and ``learn_reward`` calls, counts the reward
epochs, and, unless ``--no-det-eval``, runs its own deterministic evaluation (reedrl's
protocol: ``eval_episodes`` episodes every ``eval_every`` steps, mean action, frozen
``VecNormalize`` statistics) on a separate environment, drawing no random number from any
stream B-Pref uses.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import importlib
import importlib.metadata
import inspect
import json
import os
import platform
import runpy
import shutil
import struct
import sys
import tempfile
import time
import types
import warnings
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import mapping  # noqa: E402

T0 = time.perf_counter()


def log(message: str) -> None:
    print(f"[harness {time.perf_counter() - T0:8.1f}s] {message}", file=sys.stderr, flush=True)


# =============================================================================== gym (old API)
def _bigint_from_bytes(data: bytes) -> int:
    # gym 0.17 gym/utils/seeding.py, same arithmetic (including the extra padding int)
    sizeof_int = 4
    data += b"\0" * (sizeof_int - len(data) % sizeof_int)
    unpacked = struct.unpack(f"{len(data) // sizeof_int}I", data)
    return sum(2 ** (sizeof_int * 8 * i) * value for i, value in enumerate(unpacked))


def _int_list_from_bigint(bigint: int) -> list[int]:
    if bigint == 0:
        return [0]
    ints = []
    while bigint > 0:
        bigint, mod = divmod(bigint, 2**32)
        ints.append(mod)
    return ints


def gym_np_random(seed: int | None = None) -> tuple[np.random.RandomState, int]:
    """gym 0.17 ``seeding.np_random``: a RandomState seeded from a sha512 hash of the seed."""
    if seed is not None and not (isinstance(seed, int) and seed >= 0):
        raise ValueError(f"Seed must be a non-negative integer or omitted, not {seed!r}")
    seed = _bigint_from_bytes(os.urandom(8)) if seed is None else seed % 2**64
    digest = hashlib.sha512(str(seed).encode("utf8")).digest()
    rng = np.random.RandomState()
    rng.seed(_int_list_from_bigint(_bigint_from_bytes(digest[:8])))
    return rng, seed


class Space:
    """gym 0.17 ``spaces.Space``: the base the fork's type checks and hints name."""

    def __init__(self, shape=None, dtype=None) -> None:
        self.shape = None if shape is None else tuple(shape)
        self.dtype = None if dtype is None else np.dtype(dtype)
        self.np_random, _ = gym_np_random()

    def seed(self, seed=None) -> list[int]:
        self.np_random, seed = gym_np_random(seed)
        return [seed]

    def sample(self):
        raise NotImplementedError(f"{type(self).__name__}.sample: a type-check stand-in of this harness")

    def contains(self, x) -> bool:
        raise NotImplementedError(f"{type(self).__name__}.contains: a type-check stand-in of this harness")


class Box(Space):
    """gym 0.17 ``spaces.Box``: the constructor, seed, sample and contains."""

    def __init__(self, low, high, shape=None, dtype=np.float32) -> None:
        dtype = np.dtype(dtype)
        if shape is None:
            shape = np.shape(low)
        super().__init__(shape, dtype)
        self.low = np.broadcast_to(np.asarray(low), self.shape).astype(self.dtype)
        self.high = np.broadcast_to(np.asarray(high), self.shape).astype(self.dtype)
        self.bounded_below = -np.inf < self.low
        self.bounded_above = np.inf > self.high

    def sample(self) -> np.ndarray:
        high = self.high if self.dtype.kind == "f" else self.high.astype("int64") + 1
        sample = np.empty(self.shape)
        unbounded = ~self.bounded_below & ~self.bounded_above
        upp_bounded = ~self.bounded_below & self.bounded_above
        low_bounded = self.bounded_below & ~self.bounded_above
        bounded = self.bounded_below & self.bounded_above
        sample[unbounded] = self.np_random.normal(size=unbounded[unbounded].shape)
        sample[low_bounded] = self.np_random.exponential(size=low_bounded[low_bounded].shape) + self.low[low_bounded]
        sample[upp_bounded] = -self.np_random.exponential(size=upp_bounded[upp_bounded].shape) + self.high[upp_bounded]
        sample[bounded] = self.np_random.uniform(low=self.low[bounded], high=high[bounded], size=bounded[bounded].shape)
        if self.dtype.kind == "i":
            sample = np.floor(sample)
        return sample.astype(self.dtype)

    def contains(self, x) -> bool:
        if isinstance(x, list):
            x = np.array(x)
        return bool(x.shape == self.shape and np.all(x >= self.low) and np.all(x <= self.high))

    def __repr__(self) -> str:
        return f"Box{self.shape}"


class Discrete(Space):
    def __init__(self, n) -> None:
        super().__init__((), np.int64)
        self.n = n


class MultiDiscrete(Space):
    def __init__(self, nvec) -> None:
        self.nvec = np.asarray(nvec, dtype=np.int64)
        super().__init__(self.nvec.shape, np.int64)


class MultiBinary(Space):
    def __init__(self, n) -> None:
        super().__init__((n,), np.int8)
        self.n = n


class Dict(Space):  # gym's name
    def __init__(self, spaces=None, **kwargs) -> None:
        super().__init__(None, None)
        self.spaces = dict(spaces or {}, **kwargs)


class Tuple(Space):  # gym's name
    def __init__(self, spaces) -> None:
        super().__init__(None, None)
        self.spaces = tuple(spaces)


def flatdim(space) -> int:
    """gym 0.17 ``spaces.utils.flatdim``."""
    if isinstance(space, Box):
        return int(np.prod(space.shape))
    if isinstance(space, Discrete):
        return int(space.n)
    if isinstance(space, Tuple):
        return int(sum(flatdim(s) for s in space.spaces))
    if isinstance(space, Dict):
        return int(sum(flatdim(s) for s in space.spaces.values()))
    if isinstance(space, MultiBinary):
        return int(space.n)
    if isinstance(space, MultiDiscrete):
        return int(np.prod(space.shape))
    raise NotImplementedError(f"flatdim of {space!r}")


class Env:
    """gym 0.17 ``core.Env`` (the attributes wrappers read)."""

    metadata = {"render.modes": []}
    reward_range = (-float("inf"), float("inf"))
    spec = None

    @property
    def unwrapped(self):
        return self


class GoalEnv(Env):
    pass


class Wrapper(Env):
    """gym 0.17 ``core.Wrapper``."""

    def __init__(self, env) -> None:
        self.env = env
        self.action_space = env.action_space
        self.observation_space = env.observation_space
        self.reward_range = env.reward_range
        self.metadata = env.metadata

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(f"attempted to get missing private attribute '{name}'")
        return getattr(self.env, name)

    @property
    def spec(self):
        return self.env.spec

    def step(self, action):
        return self.env.step(action)

    def reset(self, **kwargs):
        return self.env.reset(**kwargs)

    def seed(self, seed=None):
        return self.env.seed(seed)

    def close(self):
        return getattr(self.env, "close", lambda: None)()

    @property
    def unwrapped(self):
        return self.env.unwrapped


class ObservationWrapper(Wrapper):
    pass


class RewardWrapper(Wrapper):
    pass


class ActionWrapper(Wrapper):
    pass


class TimeLimit(Wrapper):
    """gym 0.17 ``wrappers.time_limit.TimeLimit``."""

    def __init__(self, env, max_episode_steps=None) -> None:
        super().__init__(env)
        self._max_episode_steps = max_episode_steps
        self._elapsed_steps = None

    def step(self, action):
        assert self._elapsed_steps is not None, "Cannot call env.step() before calling reset()"
        observation, reward, done, info = self.env.step(action)
        self._elapsed_steps += 1
        if self._elapsed_steps >= self._max_episode_steps:
            info["TimeLimit.truncated"] = not done
            done = True
        return observation, reward, done, info

    def reset(self, **kwargs):
        self._elapsed_steps = 0
        return self.env.reset(**kwargs)


class EnvSpec:
    def __init__(self, id, **kwargs) -> None:  # gym's signature
        self.id = id


# =============================================================================== dmc2gym adapter
def _spec_to_box(specs_list) -> Box:
    from dm_env import specs

    lows, highs = [], []
    for s in specs_list:
        assert s.dtype in (np.float64, np.float32)
        dim = int(np.prod(s.shape))
        if type(s) is specs.Array:
            bound = np.inf * np.ones(dim, dtype=np.float32)
            lows.append(-bound)
            highs.append(bound)
        elif type(s) is specs.BoundedArray:
            zeros = np.zeros(dim, dtype=np.float32)
            lows.append(s.minimum + zeros)
            highs.append(s.maximum + zeros)
        else:
            raise TypeError(f"unexpected spec {s!r}")
    return Box(np.concatenate(lows), np.concatenate(highs), dtype=np.float32)


def _flatten_obs(obs) -> np.ndarray:
    return np.concatenate([np.array([v]) if np.isscalar(v) else v.ravel() for v in obs.values()], axis=0)


class DMCEnv(Env):
    """B-Pref ``custom_dmc2gym.wrappers.Custom_DMCWrapper`` for state observations (no pixels, no
    manipulation domains): same spaces, action mapping, reward sum over ``frame_skip``, ``done``
    from the time step, ``extra`` dict. The observation is what that wrapper returns: the flat
    concatenation of dm_control's float64 arrays (the fork's ``DummyVecEnv`` stores it in the
    float32 observation space's buffer)."""

    def __init__(self, domain_name, task_name, task_kwargs, visualize_reward, frame_skip, environment_kwargs) -> None:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", module=r"glfw(\.|$)")  # no display: dm_control probes GLFW
            from dm_control import suite
        assert "random" in task_kwargs, "please specify a seed, for deterministic behaviour"
        self._env = suite.load(domain_name=domain_name, task_name=task_name, task_kwargs=task_kwargs,
                               visualize_reward=visualize_reward, environment_kwargs=environment_kwargs)
        self._frame_skip = frame_skip
        self._true_action_space = _spec_to_box([self._env.action_spec()])
        self._norm_action_space = Box(-1.0, 1.0, shape=self._true_action_space.shape, dtype=np.float32)
        self._observation_space = _spec_to_box(self._env.observation_spec().values())
        self.current_state = None
        self.seed(task_kwargs.get("random", 1))

    def __getattr__(self, name):
        return getattr(self._env, name)

    @property
    def observation_space(self) -> Box:
        return self._observation_space

    @property
    def action_space(self) -> Box:
        return self._norm_action_space

    def seed(self, seed) -> None:
        self._true_action_space.seed(seed)
        self._norm_action_space.seed(seed)
        self._observation_space.seed(seed)

    def _convert_action(self, action: np.ndarray) -> np.ndarray:
        action = action.astype(np.float64)
        true_delta = self._true_action_space.high - self._true_action_space.low
        norm_delta = self._norm_action_space.high - self._norm_action_space.low
        action = (action - self._norm_action_space.low) / norm_delta
        action = action * true_delta + self._true_action_space.low
        return action.astype(np.float32)

    def step(self, action):
        assert self._norm_action_space.contains(action)
        action = self._convert_action(action)
        assert self._true_action_space.contains(action)
        reward = 0
        extra = {"internal_state": self._env.physics.get_state().copy()}
        for _ in range(self._frame_skip):
            time_step = self._env.step(action)
            reward += time_step.reward or 0
            done = time_step.last()
            if done:
                break
        obs = _flatten_obs(time_step.observation)
        self.current_state = obs
        extra["discount"] = time_step.discount
        return obs, reward, done, extra

    def reset(self):
        time_step = self._env.reset()
        obs = _flatten_obs(time_step.observation)
        self.current_state = obs
        return obs

    def close(self) -> None:
        pass


def dmc2gym_make(domain_name, task_name, seed=1, visualize_reward=True, from_pixels=False, height=84, width=84,
                 camera_id=0, frame_skip=1, episode_length=1000, environment_kwargs=None, time_limit=None,
                 channels_first=True):
    """``dmc2gym.make`` as B-Pref's custom_dmc2gym does it (``gym.make`` = the env in a TimeLimit)."""
    if from_pixels:
        raise NotImplementedError("this adapter serves state observations only")
    max_episode_steps = (episode_length + frame_skip - 1) // frame_skip
    task_kwargs = {}
    if seed is not None:
        task_kwargs["random"] = seed
    if time_limit is not None:
        task_kwargs["time_limit"] = time_limit
    env = DMCEnv(domain_name, task_name, task_kwargs, visualize_reward, frame_skip, environment_kwargs)
    return TimeLimit(env, max_episode_steps=max_episode_steps)


# =============================================================================== stubs
class _Refusing(types.ModuleType):
    """Any attribute is a callable that raises: only other tasks' code would call it."""

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)

        def unused(*_args, **_kwargs):
            raise RuntimeError(f"{self.__name__}.{name} is a stub: this harness runs DMC state tasks only")

        return unused


def _refuse_make(*_args, **_kwargs):
    raise RuntimeError("gym.make is a stub: B-Pref's PrefPPO builds its DMC envs through dmc2gym")


def install_shims() -> None:
    modules: dict[str, types.ModuleType] = {}

    def module(name: str, cls=types.ModuleType, **attrs) -> types.ModuleType:
        m = cls(name)
        for key, value in attrs.items():
            setattr(m, key, value)
        modules[name] = m
        return m

    space_types = dict(Space=Space, Box=Box, Discrete=Discrete, MultiDiscrete=MultiDiscrete, MultiBinary=MultiBinary,
                       Dict=Dict, Tuple=Tuple)
    bases = dict(Env=Env, GoalEnv=GoalEnv, Wrapper=Wrapper, ObservationWrapper=ObservationWrapper,
                 RewardWrapper=RewardWrapper, ActionWrapper=ActionWrapper)
    module("gym", **bases, Space=Space, make=_refuse_make, __version__="0.17.3 (harness shim)")
    module("gym.core", **bases)
    module("gym.spaces", **space_types)
    module("gym.spaces.utils", flatdim=flatdim)
    module("gym.spaces.dict", Dict=Dict)
    module("gym.spaces.box", Box=Box)
    module("gym.utils")
    module("gym.utils.seeding", np_random=gym_np_random)
    module("gym.wrappers", TimeLimit=TimeLimit)
    module("gym.wrappers.time_limit", TimeLimit=TimeLimit)
    module("gym.wrappers.monitoring")
    module("gym.wrappers.monitoring.video_recorder", _Refusing)
    module("gym.envs")
    module("gym.envs.registration", EnvSpec=EnvSpec, register=_refuse_make)
    module("dmc2gym", make=dmc2gym_make)
    for name in ("metaworld", "metaworld.envs", "metaworld.envs.mujoco", "metaworld.envs.mujoco.env_dict",
                 "rlkit", "rlkit.envs", "rlkit.envs.wrappers", "skimage", "skimage.util", "skimage.util.shape",
                 "mujoco_py"):
        module(name, _Refusing)
    for name, m in modules.items():  # parents hold their children, as after a real import
        parent, _, child = name.rpartition(".")
        if parent:
            setattr(modules[parent], child, m)
    for name, m in modules.items():
        if name in sys.modules:
            raise RuntimeError(f"{name} is already imported; the shims must come first")
        sys.modules[name] = m


# =============================================================================== recording
class _DryRun(Exception):
    """Raised once the model is built (``--dry-run``): nothing is trained."""


class Recorder:
    """What the harness observes of B-Pref's run; writes curve.csv, det_eval.csv and the tables."""

    def __init__(self, out: Path, eval_every: int, eval_episodes: int, eval_seed: int, det_eval: bool) -> None:
        self.out = out
        self.eval_every, self.eval_episodes, self.eval_seed, self.det_eval = eval_every, eval_episodes, eval_seed, det_eval
        self.model = None
        self.logdir: Path | None = None
        self.total_timesteps: int | None = None
        self.dumps: list[dict] = []  # B-Pref's own eval log lines, with the counters at that moment
        self.sessions: list[dict] = []
        self.iterations: list[dict] = []
        self.evals: list[dict] = []
        self.eval_env = None
        self.eval_seconds = 0.0
        self.evaluations = 0
        self.start = time.perf_counter()
        self.cpu_start = time.process_time()
        self._epochs = 0
        self._last_acc = float("nan")

    # ------------------------------------------------------------ B-Pref's own evaluation log
    def on_dump(self, step: int) -> None:
        m = self.model
        if m is None:
            return
        self.dumps.append({"step": int(step), "total_feed": int(m.total_feed), "labeled_feedback": int(m.labeled_feedback)})
        self.write_curve()

    def write_curve(self) -> int:
        """curve.csv (step, eval_return, feedback_used) from B-Pref's eval.csv + the counters."""
        if self.logdir is None or not (self.logdir / "eval.csv").exists():
            return 0
        with (self.logdir / "eval.csv").open() as f:
            rows = [(int(float(r["step"])), float(r["true_episode_reward"])) for r in csv.DictReader(f)]
        feedback = {d["step"]: d["total_feed"] for d in self.dumps}
        lines = ["step,eval_return,feedback_used"]
        lines += [f"{step},{value!r},{feedback.get(step, '')}" for step, value in rows]
        (self.out / "curve.csv").write_text("\n".join(lines) + "\n")
        return len(rows)

    # ------------------------------------------------------------ sessions
    def count_epoch(self, acc) -> None:
        self._epochs += 1
        self._last_acc = float(np.mean(acc))

    def on_session(self, step: int, first: bool, seconds: float) -> None:
        m = self.model
        rm = m.reward_model
        self.sessions.append({
            "step": int(step), "first": int(first), "total_feedback": int(m.total_feed),
            "labeled_feedback": int(m.labeled_feedback),
            "pairs_stored": int(rm.capacity if rm.buffer_full else rm.buffer_index),
            "episodes_stored": len(rm.inputs), "mb_size": int(rm.mb_size), "reward_epochs": self._epochs,
            "reward_accuracy": self._last_acc, "learn_reward_s": round(seconds, 4),
        })
        self._epochs, self._last_acc = 0, float("nan")

    # ------------------------------------------------------------ the harness's deterministic evaluation
    def maybe_evaluate(self, final: bool = False) -> None:
        """reedrl's maybe_evaluate: when the next eval_every boundary is reached (or, with final,
        when steps were taken since the last evaluation)."""
        m = self.model
        if not self.det_eval or m is None:
            return
        step = int(m.num_timesteps)
        due = step >= (self.evaluations + 1) * self.eval_every
        if not due and not (final and self.evaluations * self.eval_every < step):
            return
        started = time.perf_counter()
        returns = self._evaluate()
        seconds = time.perf_counter() - started
        self.eval_seconds += seconds
        self.evaluations = max(self.evaluations + 1, step // self.eval_every)
        self.evals.append({"step": step, "eval_return": float(np.mean(returns)), "eval_return_std": float(np.std(returns)),
                           "feedback_used": int(m.total_feed), "returns": " ".join(f"{r:.4f}" for r in returns),
                           "eval_s": round(seconds, 3)})
        with (self.out / "det_eval.csv").open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(self.evals[0]))
            writer.writeheader()
            writer.writerows(self.evals)

    def _evaluate(self) -> list[float]:
        """eval_episodes episodes of the mean action on a separate env (B-Pref's own env maker,
        its own dm_control seed), observations normalised with the training VecNormalize's
        statistics without updating them. Draws from no random stream B-Pref uses: the policy's
        mode needs no noise and the env's task has its own RandomState."""
        m = self.model
        if self.eval_env is None:
            utils = importlib.import_module("utils")
            self.eval_env = utils.ppo_make_env(m._harness_env_id, self.eval_seed)
        vecnorm = m.env  # VecNormalize (--normalize 1) or the DummyVecEnv
        normalize = getattr(vecnorm, "normalize_obs", lambda o: o)
        returns = []
        for _ in range(self.eval_episodes):
            obs, done, total = self.eval_env.reset(), False, 0.0
            while not done:
                action, _ = m.policy.predict(normalize(np.asarray(obs, np.float32)[None]), deterministic=True)
                obs, reward, done, _ = self.eval_env.step(action[0])
                total += float(reward)
            returns.append(total)
        return returns

    # ------------------------------------------------------------ tables
    def write_tables(self) -> None:
        for name, rows in (("sessions.csv", self.sessions), ("iterations.csv", self.iterations)):
            if rows:
                with (self.out / name).open("w", newline="") as f:
                    writer = csv.DictWriter(f, fieldnames=list(rows[0]))
                    writer.writeheader()
                    writer.writerows(rows)


ORIGINALS: dict[str, object] = {}
"""B-Pref's methods the harness wraps, by name (effective_settings reads their source)."""


def install_observers(recorder: Recorder, args) -> None:
    """Wrap methods of B-Pref's classes; each wrapper calls the original unchanged."""
    base = importlib.import_module("stable_baselines3.common.on_policy_with_reward_algorithm")
    ppo = importlib.import_module("stable_baselines3.ppo.ppo_with_reward")
    bpref_logger = importlib.import_module("logger")
    algo = base.OnPolicyRewardAlgorithm

    for name in ("_setup_learn", "learn_reward", "collect_rollouts", "collect_rollouts_unsuper", "learn_unsuper"):
        ORIGINALS[name] = getattr(algo, name)
    for name in ("train", "train_unsuper"):
        ORIGINALS[name] = getattr(ppo.PPO_REWARD, name)
    setup_learn = algo._setup_learn

    def _setup_learn(self, total_timesteps, *a, **k):
        out = setup_learn(self, total_timesteps, *a, **k)
        recorder.model = self
        recorder.total_timesteps = int(out[0])
        recorder.logdir = Path(self.tensorboard_log).resolve()
        rm = self.reward_model
        train_reward = rm.train_reward

        def counted_train_reward():
            acc = train_reward()
            recorder.count_epoch(acc)
            return acc

        rm.train_reward = counted_train_reward
        recorder.on_built(self)  # run.json (or --dry-run's print), before any training
        recorder.start, recorder.cpu_start = time.perf_counter(), time.process_time()
        return out

    algo._setup_learn = _setup_learn

    learn_reward = algo.learn_reward

    def timed_learn_reward(self):
        first = self.first_reward_train == 0
        t = time.perf_counter()
        learn_reward(self)
        recorder.on_session(self.num_timesteps, first, time.perf_counter() - t)

    algo.learn_reward = timed_learn_reward

    for name in ("collect_rollouts", "collect_rollouts_unsuper"):
        original = getattr(algo, name)

        def timed_collect(self, *a, _original=original, _name=name, **k):
            recorder.maybe_evaluate()  # at the top of a loop iteration, after the previous update (reedrl's point)
            t = time.perf_counter()
            result = _original(self, *a, **k)
            recorder.iterations.append({"step": int(self.num_timesteps), "phase": "unsup" if _name.endswith("unsuper") else "reward",
                                        "collect_s": round(time.perf_counter() - t, 3), "train_s": None,
                                        "wall_s": round(time.perf_counter() - recorder.start, 3),
                                        "eval_s": round(recorder.eval_seconds, 3)})
            return result

        setattr(algo, name, timed_collect)

    for name in ("train", "train_unsuper"):
        original = getattr(ppo.PPO_REWARD, name)

        def timed_train(self, *a, _original=original, **k):
            t = time.perf_counter()
            result = _original(self, *a, **k)
            if recorder.iterations:
                recorder.iterations[-1]["train_s"] = round(time.perf_counter() - t, 3)
            return result

        setattr(ppo.PPO_REWARD, name, timed_train)

    learn_unsuper = algo.learn_unsuper

    def evaluated_learn_unsuper(self, *a, **k):
        result = learn_unsuper(self, *a, **k)
        recorder.maybe_evaluate(final=True)  # reedrl evaluates after the last update too
        return result

    algo.learn_unsuper = evaluated_learn_unsuper

    dump = bpref_logger.Logger.dump

    def recorded_dump(self, step, save=True, ty=None):
        had_eval = len(self._eval_mg._meters) > 0
        dump(self, step, save=save, ty=ty)
        if had_eval and save and ty in (None, "eval"):
            recorder.on_dump(step)

    bpref_logger.Logger.dump = recorded_dump


# =============================================================================== effective settings
def _linear_layers(module) -> list:
    return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]


def effective_settings(model, total_timesteps: int, harness: dict) -> dict[str, object]:
    """What the built B-Pref objects do, under reedrl's field names (see mapping.py)."""
    policies = importlib.import_module("stable_baselines3.common.policies")
    distributions = importlib.import_module("stable_baselines3.common.distributions")
    vec_env = importlib.import_module("stable_baselines3.common.vec_env")
    buffers = importlib.import_module("stable_baselines3.common.buffers")
    reward_model = importlib.import_module("reward_model")
    policy, rm, env = model.policy, model.reward_model, model.env
    assert isinstance(policy, policies.ActorCriticPolicy)

    pi = _linear_layers(policy.mlp_extractor.policy_net)
    vf = _linear_layers(policy.mlp_extractor.value_net)
    shared = _linear_layers(policy.mlp_extractor.shared_net)
    assert not shared, "B-Pref's net_arch [dict(pi=..., vf=...)] shares no layer"
    assert [m.out_features for m in pi] == [m.out_features for m in vf], "policy and value MLPs differ"
    acts = {type(m).__name__ for m in policy.mlp_extractor.modules() if not isinstance(m, (torch.nn.Linear, torch.nn.Sequential))}
    acts.discard(type(policy.mlp_extractor).__name__)
    opt = policy.optimizer.param_groups[0]
    sde = isinstance(policy.action_dist, distributions.StateDependentNoiseDistribution)
    log_std = policy.log_std.detach()
    assert bool(torch.all(log_std == log_std.flatten()[0])), "log_std not uniform at the start"

    member = rm.ensemble[0]
    reward_linear = [m for m in member if isinstance(m, torch.nn.Linear)]
    leaky = [m for m in member if isinstance(m, torch.nn.LeakyReLU)]
    ropt = rm.opt.param_groups[0]
    teacher = next((name for name, t in mapping.TEACHERS.items()
                    if all(float(getattr(rm, k)) == float(v) for k, v in t.items())), "custom")

    # B-Pref's own methods (the harness's wrappers keep them in ORIGINALS)
    learn_src = inspect.getsource(ORIGINALS["learn_reward"])
    collect_src = inspect.getsource(ORIGINALS["collect_rollouts"])
    unsup_src = inspect.getsource(ORIGINALS["collect_rollouts_unsuper"])
    learn_unsup_src = inspect.getsource(ORIGINALS["learn_unsuper"])
    train_src = inspect.getsource(ORIGINALS["train"])
    gae_src = inspect.getsource(buffers.RolloutBuffer.compute_returns_and_advantage)
    add_batch_src = inspect.getsource(reward_model.RewardModel.add_data_batch)
    feed_types = {v: k for k, v in mapping.FEED_TYPE.items()}
    vecnorm = vec_env.unwrap_vec_normalize(env)
    dummy = env.venv if vecnorm is not None else env
    time_limit = dummy.envs[0].env  # Monitor(TimeLimit(DMCEnv))

    clip1, clip_half = float(model.clip_range(1.0)), float(model.clip_range(0.5))
    lr1, lr_half = float(model.lr_schedule(1.0)), float(model.lr_schedule(0.5))
    assert lr1 == lr_half, "B-Pref's --lr is a constant"
    env_id = model._harness_env_id
    return {
        # --- the run
        "algo": "prefppo",  # PPO_REWARD with a RewardModel and learn(unsuper_flag=1)
        "task": "dmc/" + env_id.replace("_", "-"),
        "seed": int(model.seed),
        "steps": int(total_timesteps),
        "episode_length": None if time_limit._max_episode_steps == 1000 and model.max_ep_len == 1000 else time_limit._max_episode_steps,
        "env_kwargs": {},
        "aux": "none",  # train_PrefPPO.py has no auxiliary task
        "bonus": "none",  # ... nor RUNE (that is RUNE's own train_PrefPPO_explore.py)
        "reward_from": None,
        "reward_trainer": "bt" if rm.teacher_eps_equal == 0 else "bt-soft",  # learn_reward: train_reward (CE), train_soft_reward with eps_equal > 0
        "eval_every": harness["eval_every"],  # the harness's deterministic evaluation (B-Pref has none)
        "eval_episodes": harness["eval_episodes"],
        "device": "cpu" if model.device.type == "cpu" and reward_model.device == "cpu" else str(model.device),
        "threads": torch.get_num_threads(),
        # --- PPO
        "ppo.learning_rate": lr1,
        "ppo.n_steps": int(model.n_steps),
        "ppo.batch_size": int(model.batch_size),
        "ppo.n_epochs": int(model.n_epochs),
        "ppo.unsuper_n_epochs": int(model.unsuper_n_epochs),
        "ppo.gamma": float(model.gamma),
        "ppo.gae_lambda": float(model.gae_lambda),
        "ppo.clip_range": clip1,
        "ppo.clip_decay": clip_half != clip1 and abs(clip_half - 0.5 * clip1) < 1e-12,
        "ppo.ent_coef": float(model.ent_coef),
        "ppo.vf_coef": float(model.vf_coef),
        "ppo.max_grad_norm": float(model.max_grad_norm),
        "ppo.adam_eps": float(opt["eps"]),
        "ppo.hidden_units": pi[0].out_features,
        "ppo.hidden_layers": len(pi),
        "ppo.log_std_init": float(log_std.flatten()[0]),
        "ppo.use_sde": bool(sde and policy.action_dist.full_std and not policy.action_dist.learn_features
                            and not policy.action_dist.use_expln and policy.sde_features_extractor is None),
        "ppo.sde_sample_freq": int(model.sde_sample_freq),
        # SB3 0.x's RolloutBuffer stops GAE at every done and never reads TimeLimit.truncated
        "ppo.truncation_as_terminal": "TimeLimit.truncated" not in collect_src + gae_src and "dones" in gae_src,
        "ppo.normalize_advantage": "advantages.std() + 1e-8" in train_src,
        "ppo.activation": sorted(acts),  # no reedrl field: reedrl's PPO MLPs are tanh (PPOConfig.hidden_layers)
        "ppo.ortho_init": bool(policy.ortho_init),
        "ppo.clip_range_vf": model.clip_range_vf,
        "ppo.target_kl": model.target_kl,
        # --- PrefPPO's loop
        "prefppo.num_envs": int(env.num_envs),
        "prefppo.unsup_steps": int(model.unsuper_step),
        "prefppo.normalize_obs": bool(vecnorm is not None and vecnorm.norm_obs and not vecnorm.norm_reward),
        "prefppo.clip_obs": float(vecnorm.clip_obs) if vecnorm is not None else None,
        "prefppo.vector_env": "sync" if type(dummy).__name__ == "DummyVecEnv" else type(dummy).__name__,
        "prefppo.relabel_rollout": False,  # the rollout keeps the r_hat of collection (rollout_buffer.add(pred_reward))
        "prefppo.sessions_at_episode_ends": "if num_dones > 0" in collect_src and "self.num_interactions >= self.thres_interaction" in collect_src,
        "prefppo.reward_normalized_obs": vecnorm is not None and "np.concatenate((self._last_obs, clipped_actions)" in collect_src,
        "prefppo.entropy_obs": "raw" if "get_original_obs()" in unsup_src else "normalised",
        "prefppo.value_reset": "value_net" if "self.policy.reset_value()" in learn_unsup_src else "?",
        # --- the preference schedule (pebble.*)
        "pebble.feedback": int(model.max_feed),
        "pebble.queries_per_session": int(rm.mb_size),
        "pebble.session_every": int(model.thres_interaction),
        "pebble.segment_length": int(rm.size_segment),
        "pebble.sampler": feed_types.get(int(model.feed_type), f"feed_type {model.feed_type}"),
        "pebble.first_session_uniform": "labeled_queries = self.reward_model.uniform_sampling()" in learn_src.split("else:")[0],
        "pebble.candidate_multiplier": int(rm.large_batch),
        "pebble.teacher": teacher,
        "pebble.teacher_overrides": {},
        # add_data_batch appends every episode and never trims (max_size is add_data's, PEBBLE's)
        "pebble.recent_episodes": 0 if "max_size" not in add_batch_src else int(rm.max_size),
        "pebble.reference_episodes": int(model.ep_info_buffer.maxlen),  # avg_train_true_return: safe_mean of ep_info_buffer
        # --- the reward model
        "reward.network": "base",
        "reward.obs": "state",
        "reward.ensemble_size": int(rm.de),
        "reward.hidden_units": reward_linear[0].out_features,
        "reward.hidden_layers": len(reward_linear) - 1,
        "reward.negative_slope": float(leaky[0].negative_slope),
        "reward.output": rm.activation,
        "reward.lr": float(ropt["lr"]),
        "reward.betas": [float(b) for b in ropt["betas"]],
        "reward.weight_decay": float(ropt["weight_decay"]),
        "reward.max_epochs": int(model.re_update),
        "reward.stop_accuracy": 0.97 if "if total_acc > 0.97" in learn_src else "?",
        "reward.label_margin": float(rm.label_margin),
        "reward.batch_size": int(rm.train_batch_size),  # pairs per Adam step (hard-coded 128)
        "reward.micro_batch_size": None,  # one forward per minibatch
        "reward.pair_capacity": int(rm.capacity),  # no reedrl field: labelled pairs kept (5e5; never wraps here)
        "state_entropy.k": int(inspect.signature(buffers.EntReplayBuffer.compute_state_entropy).parameters["k"].default),
    }


# =============================================================================== main
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bpref-src", required=True, type=Path, help="folder with B-Pref's train_PrefPPO.py, stable_baselines3/, ...")
    parser.add_argument("--bpref-rev", default="unknown", help="B-Pref commit (recorded only)")
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--out", type=Path, required=True, help="output folder (B-Pref's log dir is under OUT/bpref)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, help=f"--total-timesteps (default cpu-mini {mapping.CPU_MINI['steps']})")
    parser.add_argument("--eval-every", type=int, help="the harness's deterministic evaluation interval (default 32000)")
    parser.add_argument("--eval-episodes", type=int, help="its episodes per evaluation (default 5)")
    parser.add_argument("--no-det-eval", dest="det_eval", action="store_false",
                        help="skip the harness's deterministic evaluation (B-Pref's own log is written either way)")
    parser.add_argument("--reedrl-config", type=Path,
                        help="a reedrl config.json (or --print-config output) to take the settings from "
                             "(default: the cpu-mini PrefPPO values at --profile bpref in mapping.py)")
    parser.add_argument("--validate-args", action="store_true",
                        help="keep torch.distributions argument validation on (torch 2.13's default; B-Pref's "
                             "torch 1.4 had none; it never changes a result, it only raises on bad values)")
    parser.add_argument("--dry-run", action="store_true",
                        help="build B-Pref's model (in a temporary folder), print the train_PrefPPO.py flags and the "
                             "settings read back from its objects, and exit without training")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="FLAG=VALUE",
                        help="extra train_PrefPPO.py flag, applied last (e.g. --set re-num-interaction=8000); "
                             "B-Pref's own argparse rejects unknown flags")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    torch.distributions.Distribution.set_default_validate_args(args.validate_args)

    values = dict(mapping.CPU_MINI)
    if args.reedrl_config:
        loaded = json.loads(args.reedrl_config.read_text())
        flat = mapping.flatten(loaded.get("config", loaded))
        values.update({k: flat[k] for k in mapping.CPU_MINI if k in flat})
    for key, arg in (("steps", args.steps), ("eval_every", args.eval_every), ("eval_episodes", args.eval_episodes)):
        if arg is not None:
            values[key] = arg
    mapping.check_mappable(values)

    src = args.bpref_src.resolve()
    out = args.out.resolve()
    if args.dry_run:
        out = Path(tempfile.mkdtemp(prefix="bpref-prefppo-dry-"))
    work = out / "bpref"
    work.mkdir(parents=True, exist_ok=True)
    flags = mapping.bpref_flags(values, args.seed, logdir=str(work) + "/")
    for item in args.sets:
        key, sep, raw = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: expected FLAG=VALUE")
        flags = mapping.set_flag(flags, key.lstrip("-"), raw)

    install_shims()
    sys.path.insert(0, str(src))
    reward_model = importlib.import_module("reward_model")
    reward_model.device = "cpu"  # module global 'cuda' in B-Pref
    recorder = Recorder(out, int(values["eval_every"]), int(values["eval_episodes"]),
                        eval_seed=mapping.eval_env_seed(args.seed), det_eval=args.det_eval)
    install_observers(recorder, args)

    source_files = {str(f.relative_to(src)): hashlib.sha256(f.read_bytes()).hexdigest()
                    for f in sorted(src.rglob("*")) if f.is_file() and "__pycache__" not in f.parts
                    and str(f.relative_to(src)) not in mapping.HARNESS_WRITTEN}
    meta = {
        "harness": "benchmarks/harness/bpref-prefppo",
        "bpref_rev": args.bpref_rev,
        "bpref_files_sha256": source_files,
        "harness_written_files": mapping.HARNESS_WRITTEN,
        "seed": args.seed,
        "reedrl_values": values,
        "bpref_argv": flags,
        "det_eval": {"enabled": args.det_eval, "eval_every": values["eval_every"], "eval_episodes": values["eval_episodes"],
                     "env_seed": mapping.eval_env_seed(args.seed)},
        "distribution_validation": args.validate_args,
        "torch_default_seed": mapping.TORCH_DEFAULT_SEED,
        "machine": {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
                    "platform": platform.platform(), "cpus": os.cpu_count(), "threads": torch.get_num_threads()},
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "complete": False,
    }
    for dist in ("dm-control", "mujoco", "pandas", "cloudpickle", "scipy", "tensorboard"):
        try:
            meta["machine"][dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            pass

    def on_built(model) -> None:
        effective = effective_settings(model, recorder.total_timesteps, values)
        meta["effective"] = effective
        meta["bpref_logdir"] = str(recorder.logdir)
        if args.dry_run:
            dry = {"bpref_argv": flags, "effective": effective, "reedrl_values": values}
            print(json.dumps(dry, indent=1, default=str))
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "dry_run.json").write_text(json.dumps(dry, indent=2, default=str))
            raise _DryRun
        (out / "run.json").write_text(json.dumps(meta, indent=2, default=str))

    recorder.on_built = on_built

    # B-Pref's env maker takes the env id from train_PrefPPO.py's args; the eval env uses the same
    env_id = flags[flags.index("--env") + 1]  # as train_PrefPPO.py reads it (after any --set)
    base = importlib.import_module("stable_baselines3.common.on_policy_with_reward_algorithm")
    base.OnPolicyRewardAlgorithm._harness_env_id = env_id
    log(f"B-Pref {args.bpref_rev}; seed {args.seed}; torch {torch.__version__}, {torch.get_num_threads()} threads; "
        f"log dir under {work}; env {env_id}")
    log("python train_PrefPPO.py " + " ".join(flags))

    os.chdir(work)
    sys.argv = ["train_PrefPPO.py", *flags]
    # train_PrefPPO.py builds its RewardModel (3 randomly initialised nets) before PPO_REWARD's
    # set_random_seed: on B-Pref's torch 1.4 every process started from the fixed default seed
    # 67280421310721, so that ensemble began the same in every run (every --seed too); torch 2.13
    # starts from a random seed. Seeding the default generator with 1.4's value reproduces that.
    torch.manual_seed(mapping.TORCH_DEFAULT_SEED)
    try:
        runpy.run_path(str(src / "train_PrefPPO.py"), run_name="__main__")
        meta["complete"] = True
    except _DryRun:
        return
    finally:
        if args.dry_run:  # the temporary folder B-Pref's logs went to, whatever stopped the run
            os.chdir(HERE)
            shutil.rmtree(out, ignore_errors=True)
        else:
            wall = time.perf_counter() - recorder.start
            cpu = time.process_time() - recorder.cpu_start
            points = recorder.write_curve()
            recorder.write_tables()
            m = recorder.model
            meta.update({"wall_s": round(wall, 1), "cpu_s": round(cpu, 1), "wall_total_s": round(time.perf_counter() - T0, 1), "eval_s": round(recorder.eval_seconds, 1),
                         "steps_done": int(m.num_timesteps) if m is not None else 0, "curve_points": points,
                         "det_eval_points": len(recorder.evals), "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
                         "sessions": recorder.sessions})
            (out / "run.json").write_text(json.dumps(meta, indent=2, default=str))
            log(f"{'done' if meta['complete'] else 'STOPPED'}: {meta['steps_done']} steps in {wall:.0f}s wall, {cpu:.0f}s CPU "
                f"({recorder.eval_seconds:.0f}s in the harness's evaluation); {points} points of B-Pref's own log in "
                f"{out / 'curve.csv'}, {len(recorder.evals)} deterministic evaluations in {out / 'det_eval.csv'}")


if __name__ == "__main__":
    main()
