"""Build a run from its config, train it, checkpoint it, resume it.

This is the only place that reads the run config to build a loop: the loops receive their
parts, a schedule (:class:`~reedrl.algorithms.pebble.PebbleSchedule`,
:class:`~reedrl.algorithms.prefppo.PPOSchedule`) and, when they learn their reward, one
:class:`~reedrl.algorithms.preference.PreferenceLearner` built by :func:`build_preference_learner`
(the human teacher included).
"""

from __future__ import annotations

import copy
import functools
import math
import multiprocessing
import shutil
import time
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from reedrl import registry
from reedrl.agents import PPOAgent, SACAgent, StateEntropyReward
from reedrl.agents.state_entropy import StateEntropyConfig
from reedrl.algorithms.hooks import LoopHook
from reedrl.algorithms.loop import LoopState
from reedrl.algorithms.mrn import BilevelUpdate
from reedrl.algorithms.pebble import PebbleComponents, PebbleLoop, PebbleSchedule
from reedrl.algorithms.preference import PreferenceLearner
from reedrl.algorithms.prefppo import (
    ObservationNormalizer,
    PhaseStates,
    PPOSchedule,
    PrefPPOComponents,
    PrefPPOLoop,
    PrefPPOState,
)
from reedrl.algorithms.probe import RewardProbe
from reedrl.algorithms.session import FeedbackSchedule, FeedbackSession, uninformative_labels
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.replay import ReplayBuffer
from reedrl.envs import make_env
from reedrl.envs import pixels as pixel_envs
from reedrl.envs.mujoco_view import require_mujoco_env
from reedrl.envs.sharded import ShardedVectorEnv
from reedrl.errors import ConfigError, RunDirectoryError, RunWarning, UnknownNameError
from reedrl.human.config import HUMAN_TEACHER
from reedrl.queries import make_sampler
from reedrl.rewards import RewardEnsemble
from reedrl.rewards.trainers import make_reward_trainer
from reedrl.runs.config import RunConfig
from reedrl.runs.files import EPISODES_FILE, EVAL_FILE, PROBE_FILE, SESSIONS_FILE
from reedrl.runs.logger import RunLogger
from reedrl.runs.presets import feedback_schedule
from reedrl.runs.reward_reuse import (
    check_reward_source,
    load_frozen_reward,
    save_reward_model,
    write_reward_source,
)
from reedrl.runs.rundir import RunDirectory
from reedrl.teachers.base import Teacher
from reedrl.utils.device import resolve_device
from reedrl.utils.rng import derive_seed, numpy_generator, torch_generator

RNG_STREAMS = ("actions", "replay", "segments", "sampler", "hooks", "probe", "unlabelled")
UPDATE_LOG_EVERY = 1000


# ---------------------------------------------------------------------- schedules
def _loop_schedule(config: RunConfig) -> dict[str, int]:
    """The fields of :class:`~reedrl.algorithms.loop.LoopSchedule`, which every loop's has."""
    return {
        "steps": config.steps,
        "seed": config.seed,
        "checkpoint_every": config.checkpoint_every,
        "eval_every": config.eval_every,
        "eval_episodes": config.eval_episodes,
    }


def pebble_schedule(config: RunConfig) -> PebbleSchedule:
    """What the PEBBLE/SAC loop reads of ``config``."""
    return PebbleSchedule(
        **_loop_schedule(config),
        num_seed_steps=config.pebble.num_seed_steps,
        reset_updates=config.pebble.reset_updates,
        batch_size=config.sac.batch_size,
    )


def ppo_schedule(config: RunConfig) -> PPOSchedule:
    """What the PPO loop reads of ``config``."""
    return PPOSchedule(
        **_loop_schedule(config),
        num_envs=config.prefppo.num_envs,
        rollout_steps=config.ppo.n_steps,
        epochs=config.ppo.n_epochs,
        unsupervised_epochs=config.ppo.unsuper_n_epochs,
        relabel_rollout=config.prefppo.relabel_rollout,
        sessions_at_episode_ends=config.prefppo.sessions_at_episode_ends,
        reward_normalized_obs=config.prefppo.reward_normalized_obs,
    )


def session_schedule(config: RunConfig) -> FeedbackSchedule:
    """When the loop of ``config`` holds its feedback sessions and what each asks
    (:func:`~reedrl.runs.presets.feedback_schedule`: PrefPPO's at rollout boundaries)."""
    pebble = config.pebble
    first, every = feedback_schedule(config)
    return FeedbackSchedule(
        feedback=pebble.feedback,
        queries_per_session=pebble.queries_per_session,
        first_session_step=first,
        session_every=every,
        segment_length=pebble.segment_length,
        recent_episodes=pebble.recent_episodes,
        reference_episodes=pebble.reference_episodes,
        reward_batch_size=config.reward.batch_size,
    )


# ---------------------------------------------------------------------- components
def _set_up_torch(config: RunConfig) -> torch.device:
    """The run's device, with torch's thread count set when the config fixes one."""
    device = resolve_device(config.device)
    if config.threads:
        torch.set_num_threads(config.threads)
    return device


def build_components(config: RunConfig, run_dir: RunDirectory, resume: bool) -> PebbleComponents:
    """The PEBBLE/SAC loop's components (``algo=sac|pebble``); seeding happens here and only here."""
    device = _set_up_torch(config)
    pixels = config.renders_frames
    if pixels:
        pixel_envs.default_gl_backend()  # no effect once dm_control/mujoco are imported
    # Same construction seed for both: it fixes what the task is (a MetaWorld env's goal);
    # the episodes differ through their reset seeds.
    env_seed = derive_seed(config.seed, "env")
    env = make_env(config.task, seed=env_seed, episode_length=config.episode_length, env_kwargs=config.env_kwargs)
    eval_env = make_env(config.task, seed=env_seed, episode_length=config.episode_length, env_kwargs=config.env_kwargs)
    obs_dim = int(env.observation_space.shape[0])
    act_dim = int(env.action_space.shape[0])
    # A pixel reward model sees frames of the training env; the policy still acts on state.
    frames = pixel_envs.frame_shape(config.task, config.pixels.size) if pixels else None
    agent = SACAgent(obs_dim, act_dim, config.sac, device=device, generator=torch_generator(config.seed, "sac", device=device))
    capture_state, sim_state_dim = _human_state_capture(config, env)
    parts = PebbleComponents(
        schedule=pebble_schedule(config),
        env=env,
        eval_env=eval_env,
        agent=agent,
        buffer=ReplayBuffer(obs_dim, act_dim, config.capacity, frame_shape=frames, bonuses=config.bonus != "none",
                            sim_state_dim=sim_state_dim),
        device=device,
        rngs={name: numpy_generator(config.seed, name) for name in RNG_STREAMS},
        capture_state=capture_state,
    )
    if config.reward_from is not None:
        parts.frozen_reward = load_frozen_reward(config, device, frames)
    if pixels:
        parts.render_frame = functools.partial(
            pixel_envs.render_frame, size=config.pixels.size, shadows=config.pixels.shadows
        )
    if config.algo == "pebble":
        learner = build_preference_learner(config, run_dir, resume, obs_dim, act_dim, env.episode_length, device, parts.rngs, frames)
        parts.learner = learner
        if config.reward_trainer == "mrn":
            parts.bilevel = BilevelUpdate(config.mrn, config.pebble, config.sac, learner.reward_model, learner.reward_trainer,
                                          learner.preferences)
    return parts


def build_ppo_components(config: RunConfig, run_dir: RunDirectory, resume: bool) -> PrefPPOComponents:
    """The PPO loop's components (``algo=ppo|prefppo``); seeding happens here and only here."""
    device = _set_up_torch(config)
    envs = make_vector_env(config)
    eval_env = make_env(config.task, seed=derive_seed(config.seed, "env"), episode_length=config.episode_length, env_kwargs=config.env_kwargs)
    obs_dim = int(envs.single_observation_space.shape[0])
    act_dim = int(envs.single_action_space.shape[0])
    agent = PPOAgent(obs_dim, act_dim, config.ppo, device=device, generator=torch_generator(config.seed, "ppo", device=device))
    capture_state, sim_state_dim = _human_state_capture(config, eval_env)
    parts = PrefPPOComponents(
        schedule=ppo_schedule(config),
        envs=envs,
        eval_env=eval_env,
        agent=agent,
        buffer=ReplayBuffer(obs_dim, act_dim, config.capacity, sim_state_dim=sim_state_dim),
        device=device,
        rngs={name: numpy_generator(config.seed, name) for name in RNG_STREAMS},
        obs_normalizer=ObservationNormalizer(obs_dim, config.prefppo.clip_obs, config.prefppo.normalize_obs),
        # the sync vector env's own envs (check_human refuses async ones with the human teacher)
        capture_states=None if capture_state is None else lambda vector: np.stack([capture_state(e) for e in vector.envs]),
    )
    if config.algo == "prefppo":
        parts.phase_states = PhaseStates(obs_dim)
        parts.learner = build_preference_learner(config, run_dir, resume, obs_dim, act_dim, eval_env.episode_length, device, parts.rngs)
    return parts


def build_preference_learner(
    config: RunConfig,
    run_dir: RunDirectory,
    resume: bool,
    obs_dim: int,
    act_dim: int,
    episode_length: int,
    device: torch.device,
    rngs: dict[str, np.random.Generator],
    frames: tuple[int, int, int] | None = None,
) -> PreferenceLearner:
    """The preference learner of PEBBLE and PrefPPO: reward ensemble and trainer, teacher,
    sampler, the hooks (REED, the reward probe, the query recorder), RUNE's bonus, the entropy
    reward and the durable preference log (reopened on resume), seeded from the run seed.
    ``rngs``: the loop's named generators, which the sessions and the probe draw from."""
    pebble = config.pebble
    entropy = StateEntropyReward(k=StateEntropyConfig().k, device=device)
    reward_model = RewardEnsemble(
        frames or obs_dim, act_dim, config.reward, device=device, generator=torch_generator(config.seed, "reward", device=device)
    )
    hooks: list[LoopHook] = []
    aux = registry.get("aux", config.aux)
    if aux.build is not None:
        # REED's stream is "reed", as in every run so far; another auxiliary task draws from "aux".
        stream = "reed" if aux.section == "reed" else "aux"
        hooks.append(aux.build(reward_model, torch_generator(config.seed, stream, device=device), _section(config, aux)))
    if pebble.reward_probe_size > 0:
        hooks.append(RewardProbe(pebble.reward_probe_size, rngs["probe"]))
    if resume and run_dir.preferences_path.exists():
        preferences = PreferenceDataset.open(run_dir.preferences_path)
    else:
        preferences = PreferenceDataset.create(run_dir.preferences_path, obs_dim, act_dim, config.stored_segment_length, frame_shape=frames)
    reward_trainer = make_reward_trainer(
        config.reward_trainer, reward_model, config.reward, numpy_generator(config.seed, "reward-trainer"),
        surf=config.surf, segment_length=pebble.segment_length, recent_episodes=pebble.recent_episodes,
    )
    if _records_queries(config):
        from reedrl.human.record import QueryRecorder

        hooks.append(QueryRecorder.for_run(config, run_dir.path, window=reward_trainer.window))
    session = FeedbackSession(
        session_schedule(config), reward_model, reward_trainer, _make_run_teacher(config, run_dir, episode_length),
        make_sampler(pebble.sampler, candidate_multiplier=pebble.candidate_multiplier), preferences, hooks, rngs,
    )
    return PreferenceLearner(session, entropy, bonus=_build_bonus(config), relabel_chunk=pebble.relabel_chunk)


def _section(config: RunConfig, method: registry.Method) -> Any:
    """The config section a registered method reads (``config.reed``, ``config.rune``), or None."""
    return getattr(config, method.section) if method.section is not None else None


def _build_bonus(config: RunConfig) -> Any:
    """The run's exploration bonus on r_hat (``bonus``; RUNE's :class:`~reedrl.rewards.rune.RuneBonus`), or None."""
    method = registry.get("bonus", config.bonus)
    return method.build(_section(config, method)) if method.build is not None else None


# ---------------------------------------------------------------------- vector envs
def resolve_vector_env(config: RunConfig) -> str:
    """``prefppo.vector_env`` with ``auto`` resolved: ``sharded`` for a simulator task (DMC,
    MetaWorld) when the run has 2+ torch threads (``threads``, or torch's default when unset),
    needs no simulator states from the envs (a human teacher's clips or ``human.record`` read
    them in this process) and the platform has a forkserver (not Windows); else ``sync``. A toy
    task's envs are too cheap to pay for a process hop per step; a one-thread run (a sweep's)
    keeps to its core."""
    choice = config.prefppo.vector_env
    if choice != "auto":
        return choice
    threads = config.threads if config.threads is not None else torch.get_num_threads()
    simulator = config.task.startswith(("dmc/", "metaworld/"))
    needs_states = config.pebble.teacher == HUMAN_TEACHER or config.human.record
    # The workers start from a forkserver, which Windows lacks.
    forkserver = "forkserver" in multiprocessing.get_all_start_methods()
    sharded = simulator and threads >= 2 and not needs_states and forkserver
    return "sharded" if sharded else "sync"


def make_vector_env(config: RunConfig) -> gym.vector.VectorEnv:
    """``prefppo.num_envs`` copies of the task (one construction seed: a MetaWorld goal is the
    run's, as for SAC), sync, async or sharded (:func:`resolve_vector_env`), with autoreset
    disabled (the loop resets, seeded)."""
    env_seed = derive_seed(config.seed, "env")
    build = functools.partial(make_env, config.task, seed=env_seed, episode_length=config.episode_length, env_kwargs=config.env_kwargs)
    fns = [build] * config.prefppo.num_envs
    kind = resolve_vector_env(config)
    if kind == "sharded":
        return ShardedVectorEnv(fns, num_workers=config.prefppo.env_workers)
    cls = gym.vector.SyncVectorEnv if kind == "sync" else gym.vector.AsyncVectorEnv
    return cls(fns, autoreset_mode=gym.vector.AutoresetMode.DISABLED)


# ---------------------------------------------------------------------- the human teacher
def _make_run_teacher(config: RunConfig, run_dir: RunDirectory, episode_length: int) -> Teacher:
    """The run's teacher: a B-Pref synthetic preset, or a person in the browser (``human``)."""
    pebble = config.pebble
    if pebble.teacher == HUMAN_TEACHER:
        from reedrl.human.teacher import HumanTeacher

        return HumanTeacher.for_run(config, run_dir.path)
    return _build_teacher(config, episode_length, seed=derive_seed(config.seed, "teacher"))


def _build_teacher(config: RunConfig, episode_length: int, seed: int) -> Teacher:
    """A registered synthetic teacher (``pebble.teacher``: a B-Pref preset or a plugin's) with
    ``pebble.teacher_overrides``."""
    pebble = config.pebble
    build = registry.get("teacher", pebble.teacher).build
    if build is None:
        raise UnknownNameError("teacher", pebble.teacher, [name for name in registry.names("teacher") if name != HUMAN_TEACHER])
    return build(segment_length=pebble.segment_length, episode_length=episode_length, seed=seed, **pebble.teacher_overrides)


def _records_queries(config: RunConfig) -> bool:
    """A synthetic-teacher run that keeps its queries for people to relabel (``human.record``)."""
    return config.learns_reward and config.human.record and config.pebble.teacher != HUMAN_TEACHER


def _human_state_capture(config: RunConfig, env: Any) -> tuple[Any, int | None]:
    """``(capture, state size)`` of the simulator state the buffer keeps for clips, only
    with the human teacher or ``human.record``: other runs store nothing more."""
    if not (config.learns_reward and (config.pebble.teacher == HUMAN_TEACHER or config.human.record)):
        return None, None
    from reedrl.human.clips import state_capture

    capture = state_capture(config.task)
    return capture, int(capture(env).shape[0])


# ---------------------------------------------------------------------- checkpoints
def _component_states(parts: PebbleComponents | PrefPPOComponents, state: LoopState) -> dict[str, Any]:
    out: dict[str, Any] = {
        "loop": copy.deepcopy(vars(state)),
        "agent": parts.agent.state_dict(),
        "rngs": {name: rng.bit_generator.state for name, rng in parts.rngs.items()},
    }
    # A run without a learner has no hooks; the key stays, as in every checkpoint so far.
    out.update(parts.learner.state_dict() if parts.learner is not None else {"hooks": []})
    if isinstance(parts, PrefPPOComponents):
        out["obs_normalizer"] = parts.obs_normalizer.state_dict()
        if parts.phase_states is not None:
            out["phase_states"] = parts.phase_states.state_dict()
    return out


def _restore(parts: PebbleComponents | PrefPPOComponents, saved: dict[str, Any]) -> LoopState:
    parts.agent.load_state_dict(saved["agent"])
    for name, rng_state in saved["rngs"].items():
        parts.rngs[name].bit_generator.state = rng_state
    if parts.learner is not None:
        parts.learner.load_state_dict(saved)
    if isinstance(parts, PrefPPOComponents):
        parts.obs_normalizer.load_state_dict(saved["obs_normalizer"])
        if "phase_states" in saved:
            assert parts.phase_states is not None
            parts.phase_states.load_state_dict(saved["phase_states"])
        elif parts.phase_states is not None:  # checkpointed after the unsupervised phase
            parts.phase_states = None
    # A checkpoint written before the loops recorded CPU time: its count so far is unknown.
    loop = {"cpu_time": math.nan, **saved["loop"]}
    return PrefPPOState(**loop) if isinstance(parts, PrefPPOComponents) else LoopState(**loop)


class _Progress:
    """tqdm bar: step, steps/s, feedback used/budget, last evaluation return."""

    def __init__(self, config: RunConfig, initial: int, enabled: bool) -> None:
        self.config = config
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=config.steps, initial=initial, unit="step", mininterval=1.0, dynamic_ncols=True)

    def update(self, state: LoopState, force: bool = False) -> None:
        if self.bar is None:
            return
        if force or state.step % 200 == 0:
            self.bar.n = state.step
            postfix = {"eval": f"{state.last_eval_return:.1f}"}
            if self.config.algo == "pebble":
                postfix["feedback"] = f"{state.feedback_used}/{self.config.pebble.feedback}"
            self.bar.set_postfix(postfix, refresh=False)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def train(
    run_dir: RunDirectory,
    resume: bool = False,
    progress: bool = True,
    remove_on_setup_failure: bool = False,
    accept_label_loss: bool = False,
) -> dict[str, Any]:
    """Train (or resume) the run in ``run_dir``; returns the summary written to ``summary.json``.

    ``remove_on_setup_failure``: a new run whose set-up fails (components, labelling server)
    leaves nothing behind, so the corrected command can run under the same name.
    ``accept_label_loss``: resume although the preference log lacks labels the checkpoint
    counted (:func:`check_preference_log`); the damaged log is kept beside it first.
    """
    config = run_dir.config
    parts: PebbleComponents | PrefPPOComponents
    state: LoopState
    checkpoint = run_dir.latest_checkpoint() if resume else None
    saved = _load_checkpoint_state(run_dir, checkpoint) if checkpoint is not None else None
    if resume:
        check_preference_log(run_dir, saved, accept_label_loss)
    try:
        if config.uses_ppo:
            parts, state = build_ppo_components(config, run_dir, resume), PrefPPOState()
        else:
            parts, state = build_components(config, run_dir, resume), LoopState()
    except BaseException:
        if remove_on_setup_failure:
            shutil.rmtree(run_dir.path, ignore_errors=True)
        raise
    if resume:
        if checkpoint is not None:
            assert saved is not None
            try:
                parts.buffer = ReplayBuffer.load(checkpoint / "buffer")
                if isinstance(parts, PebbleComponents) and (parts.buffer.bonuses is not None) != (config.bonus != "none"):
                    raise ValueError(f"its buffer {'has' if parts.buffer.bonuses is not None else 'lacks'} "
                                     f"reward bonuses but the config says bonus={config.bonus}")
                state = _restore(parts, saved)
            except Exception as exc:  # noqa: BLE001 - whatever a damaged file raises, one line
                raise RunDirectoryError(
                    f"cannot resume {run_dir.path}: checkpoint {checkpoint} is unreadable ({_one_line(exc)})"
                ) from None
        for filename in (EVAL_FILE, EPISODES_FILE):
            run_dir.truncate_csv(filename, state.step)
        # The sessions the checkpoint holds keep their rows; a session at the checkpoint's step
        # runs again only if it came after the checkpoint (PEBBLE's; PrefPPO's comes before).
        for filename in (SESSIONS_FILE, PROBE_FILE):
            run_dir.truncate_csv(filename, sessions=state.sessions)

    sitting = run_dir.record_sitting(state.step, resume)
    logger = RunLogger(run_dir.path, purge_step=state.step if resume else None)
    learner = parts.learner
    probe = next((h for h in learner.hooks if isinstance(h, RewardProbe)), None) if learner is not None else None
    bar = _Progress(config, state.step, progress)
    wall_start = time.perf_counter()

    metaworld = config.task.startswith("metaworld/")

    def on_event(event: str, s: Any, data: dict[str, Any]) -> None:
        if event == "step":
            bar.update(s)
        elif event == "update":  # the loop emits it every UPDATE_LOG_EVERY steps
            logger.scalars({k: float(v) for k, v in data.items()}, s.step)
        elif event == "episode":
            logger.row(EPISODES_FILE, {"step": s.step, "episode": s.episode, "return": data["episode_return"], "success": data["episode_success"]})
            logger.scalars({"train/episode_return": data["episode_return"]}, s.step)
        elif event == "session":
            logger.scalars(data, s.step)
            logger.row(SESSIONS_FILE, {"step": s.step, "session": s.sessions - 1, **data})  # 0-based, as the preference log
            if probe is not None and probe.latest is not None:
                logger.row(PROBE_FILE, probe.row(s.step, s.sessions - 1))
            assert learner is not None
            if (warning := uninformative_labels(learner.preferences.session_labels(s.sessions - 1), s.sessions - 1)):
                warnings.warn(RunWarning(f"{run_dir.path.name}: {warning}"), stacklevel=2)
        elif event == "eval":
            returns, successes = data["returns"], data["successes"]
            row = {
                "step": s.step,
                "episode": s.episode,
                "eval_return": float(np.mean(returns)),
                "eval_return_std": float(np.std(returns)),
                "success_rate": float(np.mean(successes)) if metaworld else math.nan,
                "feedback_used": s.feedback_used,
                "feedback_labelled": s.feedback_labelled,
                "reward_accuracy": s.reward_accuracy,
                "wall_time": s.wall_time,
            }
            logger.row(EVAL_FILE, row)
            logger.scalars({"eval/return": row["eval_return"], "eval/success_rate": row["success_rate"]}, s.step)
            bar.update(s, force=True)
        elif event == "checkpoint":
            run_dir.save_checkpoint(s.step, _component_states(parts, s), parts.buffer)

    try:
        if isinstance(parts, PrefPPOComponents):
            assert isinstance(state, PrefPPOState)
            state = PrefPPOLoop(parts, state, on_event).run()
        else:
            assert isinstance(state, LoopState)
            state = PebbleLoop(parts, state, on_event, update_metrics_every=UPDATE_LOG_EVERY).run()
    finally:
        bar.close()
        logger.close()
        if learner is not None:
            learner.close()  # the human teacher's labelling server, the query recorder's store
    if learner is not None:
        save_reward_model(run_dir.path, learner.reward_model)
    summary = {
        "task": config.task,
        "algo": config.algo,
        "seed": config.seed,
        "steps": state.step,
        "episodes": state.episode,
        "final_eval_return": state.last_eval_return,
        "final_success_rate": state.last_eval_success if metaworld else None,
        "feedback_used": state.feedback_used,
        "feedback_labelled": state.feedback_labelled,
        "reward_accuracy": None if math.isnan(state.reward_accuracy) else state.reward_accuracy,
        "wall_time_s": state.wall_time,
        "cpu_time_s": None if math.isnan(state.cpu_time) else state.cpu_time,
        "wall_time_this_session_s": time.perf_counter() - wall_start,
        "device": str(parts.device),
        # The machine of the sitting that finished the run; sittings.jsonl has every sitting's.
        "machine": sitting["machine"],
        "sittings": len(run_dir.sittings()),
    }
    if learner is not None:
        # From the durable log, so sessions of every sitting count.
        labels = learner.preferences.session_labels
        summary["label_warnings"] = [w for i in learner.preferences.session_ids if (w := uninformative_labels(labels(i), i))]
    run_dir.write_summary(summary)
    return summary


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def _load_checkpoint_state(run_dir: RunDirectory, checkpoint: Path) -> dict[str, Any]:
    """The checkpoint's ``state.pt`` (on the run's device); a damaged one is a one-line error."""
    try:
        saved = torch.load(checkpoint / "state.pt", map_location=resolve_device(run_dir.config.device), weights_only=False)
        if not isinstance(saved, dict) or "loop" not in saved:
            raise ValueError("not a reedrl checkpoint state")
        return saved
    except Exception as exc:  # noqa: BLE001 - random bytes raise UnpicklingError, a cut file EOFError, ...
        raise RunDirectoryError(f"cannot resume {run_dir.path}: checkpoint {checkpoint} is unreadable ({_one_line(exc)})") from None


ACCEPT_LABEL_LOSS_FLAG = "--accept-label-loss"


def check_preference_log(run_dir: RunDirectory, saved: dict[str, Any] | None, accept: bool) -> None:
    """Refuse to resume, in one line saying what is lost, when the preference log lacks labels
    the checkpoint counted: the log missing, or damaged so that fewer queries than the
    checkpoint's can be read (labels are paid for; a person's cost minutes each). With
    ``accept`` the damaged log is copied beside it (``preferences.log.damaged-<time>``) and the
    run goes on with what can be read. A log that holds more queries than the checkpoint is
    normal (labels given after it): the resumed session reuses them."""
    if not run_dir.config.learns_reward or saved is None:
        return
    loop = saved["loop"]
    # Checkpoints record the log's query count since issue 26; before, the loop's counter of
    # queries labelled (each one stored before it was counted) is the floor.
    expected = int(saved.get("preference_queries", loop.get("feedback_labelled", 0)))
    path = run_dir.preferences_path
    if not path.exists():
        readable, problem = 0, "is missing"
    else:
        try:
            readable = PreferenceDataset.open(path).num_queries
            problem = f"holds only {readable} readable queries"
        except RunDirectoryError as exc:
            readable, problem = 0, f"is damaged ({exc})"
    if readable >= expected:
        return
    lost = expected - readable
    if not accept:
        raise RunDirectoryError(
            f"cannot resume {run_dir.path}: {path.name} {problem}, but its checkpoint counted {expected} queries: "
            f"{lost} labelled queries would be lost; restore the file, or resume with {ACCEPT_LABEL_LOSS_FLAG} to "
            f"train on without them"
        )
    if path.exists():
        shutil.copy2(path, path.with_name(f"{path.name}.damaged-{int(time.time())}"))
        try:
            PreferenceDataset.open(path)
        except RunDirectoryError:
            path.unlink()  # unreadable as a whole: the run starts a new log (its copy is kept)
    warnings.warn(RunWarning(f"{run_dir.path}: resuming without {lost} labelled queries the checkpoint counted "
                                f"({ACCEPT_LABEL_LOSS_FLAG})"), stacklevel=2)


def default_run_name(config: RunConfig) -> str:
    """Short, stable run name: ``walker-walk-pebble-s0`` (``walker-walk-sac-reuse-s0`` for reward reuse)."""
    task = config.task.split("/", 1)[1]
    algo = f"{config.algo}-reuse" if config.reward_from is not None else config.algo
    return f"{task}-{algo}-s{config.seed}"


def new_run(config: RunConfig, out: Path, name: str | None = None) -> RunDirectory:
    """Create the run directory ``out/name`` (``name`` one folder name: no ``/`` or ``..``)."""
    if name is not None and (not name.strip() or "/" in name or "\\" in name or name in (".", "..") or ".." in Path(name).parts):
        raise ConfigError(f"--name {name!r}: a run name is one folder name inside --out (no '/', no '..')")
    try:
        run_dir = RunDirectory.create(Path(out) / (name or default_run_name(config)), config)
    except OSError as exc:  # a parent that is a file, read-only, a missing device, ...
        raise RunDirectoryError(f"--out {out}: cannot create the run folder there ({exc.strerror or exc})") from None
    if config.reward_from is not None:
        write_reward_source(run_dir.path, config)
    return run_dir


def check_components(config: RunConfig) -> None:
    """Fail (before anything is written) on names or values the components would reject, and
    on sizes the machine cannot hold (:func:`check_sizes`)."""
    resolve_device(config.device)
    if config.reward_from is not None:
        check_reward_source(config)
    frames = pixel_envs.frame_shape(config.task, config.pixels.size) if config.renders_frames else None  # toy: none
    env = make_env(config.task, seed=0, episode_length=config.episode_length, env_kwargs=config.env_kwargs)
    episode_length = env.episode_length
    if not config.task.startswith(("dmc/", "metaworld/", "toy/")):
        # Another suite's frames and clip states are a MuJoCo env's (reedrl.envs.mujoco_view).
        if config.renders_frames:
            require_mujoco_env(env, config.task, "reward.obs=pixels")
        if config.learns_reward and (config.pebble.teacher == HUMAN_TEACHER or config.human.record):
            require_mujoco_env(env, config.task, "human labelling (pebble.teacher=human, human.record)")
    check_sizes(config, int(env.observation_space.shape[0]), int(env.action_space.shape[0]), episode_length, frames)
    if config.learns_reward:
        pebble = config.pebble
        # The first session draws its segments from complete episodes.
        if config.algo == "pebble" and pebble.first_session_step < episode_length:
            raise ConfigError(
                f"pebble.num_seed_steps + pebble.num_unsup_steps = {pebble.first_session_step}: the first feedback "
                f"session needs a complete episode ({episode_length} steps on {config.task}) before it"
            )
        if config.stored_segment_length > episode_length:
            if config.reward_trainer == "surf":
                raise ConfigError(
                    f"pebble.segment_length + 2 * surf.window = {config.stored_segment_length}: SURF's stored segments "
                    f"must fit in an episode ({episode_length} steps on {config.task})"
                )
            raise ConfigError(
                f"pebble.segment_length={pebble.segment_length}: a query segment must fit in an episode "
                f"({episode_length} steps on {config.task})"
            )
        first, _ = feedback_schedule(config)
        if config.algo == "prefppo" and first // config.prefppo.num_envs < episode_length:
            raise ConfigError(
                f"prefppo.unsup_steps={config.prefppo.unsup_steps}: the first feedback session (step {first}, "
                f"{first // config.prefppo.num_envs} steps per env) needs a complete episode ({episode_length} steps) before it"
            )
        if pebble.teacher not in registry.names("teacher"):
            raise UnknownNameError("teacher", pebble.teacher, registry.names("teacher"))
        if pebble.teacher == HUMAN_TEACHER:
            from reedrl.human.teacher import check_human

            check_human(config.task, config.algo, config.human, resolve_vector_env(config))
        else:
            if config.human.record:
                from reedrl.human.teacher import check_states

                check_states(config.task, config.algo, resolve_vector_env(config), "human.record=true")
            _build_teacher(config, episode_length, seed=0)
        make_sampler(pebble.sampler, candidate_multiplier=pebble.candidate_multiplier)


def _mlp_parameters(inputs: int, units: int, layers: int, outputs: int) -> int:
    return inputs * units + units + max(layers - 1, 0) * (units * units + units) + units * outputs + outputs


def check_sizes(
    config: RunConfig, obs_dim: int, act_dim: int, episode_length: int, frames: tuple[int, int, int] | None = None
) -> None:
    """Refuse, naming the field and the estimate, a replay buffer too small for the loop or a
    run whose buffer or networks cannot fit in this machine's memory (``--steps 1e13`` would ask
    for 873 TiB, ``sac.hidden_units=1e7`` for 400 TB, only once the run had started)."""
    from reedrl.utils.machine import physical_memory_bytes

    capacity = config.capacity
    capacity_field = "replay_capacity" if config.replay_capacity is not None else "steps"
    default_note = "" if config.replay_capacity is not None else " (replay_capacity defaults to steps; set it to keep fewer)"
    if not config.uses_ppo or config.learns_reward:
        # SAC samples batches from it and a session draws its segments from complete episodes;
        # PrefPPO keeps each env's episodes for its queries.
        envs = config.prefppo.num_envs if config.uses_ppo else 1
        needed = max(episode_length * envs, 0 if config.uses_ppo else config.sac.batch_size)
        if capacity < needed:
            why = (f"one complete episode of each of the {envs} envs ({episode_length} steps each)" if config.uses_ppo
                   else f"a complete episode ({episode_length} steps) and an SAC batch ({config.sac.batch_size})")
            raise ConfigError(f"replay_capacity={capacity}: the replay buffer must hold {why}; at least {needed}")
    available = physical_memory_bytes()
    if available is None:
        return
    per_step = 4 * (2 * obs_dim + act_dim + 5) + (int(np.prod(frames)) if frames is not None else 0)
    buffer_bytes = capacity * per_step
    if buffer_bytes > available:
        raise ConfigError(
            f"{capacity_field}={capacity}: the replay buffer would need {_size(buffer_bytes)} "
            f"({per_step} bytes per step) and this machine has {_size(available)}; lower it{default_note}"
        )
    # Parameters with their gradients and Adam's two moments (x4); SAC's target critics (x1).
    if config.uses_ppo:
        ppo = config.ppo
        networks = [("ppo.hidden_units", 4 * (_mlp_parameters(obs_dim, ppo.hidden_units, ppo.hidden_layers, act_dim)
                                              + _mlp_parameters(obs_dim, ppo.hidden_units, ppo.hidden_layers, 1)))]
    else:
        sac = config.sac
        actor = _mlp_parameters(obs_dim, sac.hidden_units, sac.hidden_layers, 2 * act_dim)
        critic = 2 * _mlp_parameters(obs_dim + act_dim, sac.hidden_units, sac.hidden_layers, 1)
        networks = [("sac.hidden_units", 4 * (actor + critic) + critic)]
    if config.learns_reward or config.reward_from is not None:
        reward = config.reward
        member = _mlp_parameters(obs_dim + act_dim, reward.hidden_units, reward.hidden_layers, 1)
        networks.append(("reward.hidden_units", 4 * reward.ensemble_size * member))
    for field_name, parameters in networks:
        if 4 * parameters > available:
            units = field_name.replace("hidden_units", "hidden_units=")
            value = getattr(config, field_name.split(".")[0]).hidden_units
            raise ConfigError(
                f"{units}{value}: the networks would need {_size(4 * parameters)} ({parameters:,} floats with "
                f"gradients and Adam moments) and this machine has {_size(available)}; lower it"
            )


def _size(num_bytes: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if num_bytes < 1024 or unit == "PiB":
            return f"{num_bytes:.0f} {unit}" if unit == "bytes" else f"{num_bytes:.1f} {unit}"
        num_bytes /= 1024
    raise AssertionError("unreachable")
