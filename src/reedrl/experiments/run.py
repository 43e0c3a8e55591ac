"""Build a run from its config, train it, checkpoint it, resume it."""

from __future__ import annotations

import copy
import functools
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reedrl.agents import PPOAgent, SACAgent, StateEntropyReward
from reedrl.agents.state_entropy import StateEntropyConfig
from reedrl.algorithms.hooks import LoopHook, RewardTrainer
from reedrl.algorithms.mrn import BilevelUpdate
from reedrl.algorithms.pebble import LoopComponents, LoopState, PebbleLoop
from reedrl.algorithms.prefppo import (
    ObservationNormalizer,
    PhaseStates,
    PrefPPOComponents,
    PrefPPOLoop,
    PrefPPOState,
    make_vector_env,
    resolve_vector_env,
)
from reedrl.algorithms.probe import PROBE_FILE, RewardProbe
from reedrl.data.preferences import PreferenceDataset
from reedrl.data.replay import ReplayBuffer
from reedrl.envs import make_env
from reedrl.envs import pixels as pixel_envs
from reedrl.errors import ConfigError, RunDirectoryError, UnknownNameError
from reedrl.experiments.config import RunConfig
from reedrl.experiments.logger import RunLogger
from reedrl.experiments.presets import feedback_schedule
from reedrl.experiments.reward_reuse import (
    check_reward_source,
    load_frozen_reward,
    save_reward_model,
    write_reward_source,
)
from reedrl.experiments.rundir import RunDirectory
from reedrl.human.config import HUMAN_TEACHER
from reedrl.queries import make_sampler
from reedrl.queries.base import QuerySampler
from reedrl.rewards import RewardEnsemble
from reedrl.rewards.rune import RuneBonus
from reedrl.rewards.trainers import make_reward_trainer
from reedrl.teachers import TEACHER_PRESETS, make_teacher
from reedrl.teachers.base import Teacher
from reedrl.utils.device import resolve_device
from reedrl.utils.rng import derive_seed, numpy_generator, torch_generator

RNG_STREAMS = ("actions", "replay", "segments", "sampler", "hooks", "probe", "unlabelled")
UPDATE_LOG_EVERY = 1000


def build_components(config: RunConfig, run_dir: RunDirectory, resume: bool) -> LoopComponents:
    """Instantiate every component of the run; seeding happens here and only here."""
    device = resolve_device(config.device)
    if config.threads:
        torch.set_num_threads(config.threads)
    pixels = config.renders_frames
    if pixels:
        pixel_envs.default_gl_backend()  # no effect once dm_control/mujoco are imported
    # Same construction seed for both: it fixes what the task is (a MetaWorld env's goal);
    # the episodes differ through their reset seeds.
    env_seed = derive_seed(config.seed, "env")
    env = make_env(config.task, seed=env_seed, episode_length=config.episode_length)
    eval_env = make_env(config.task, seed=env_seed, episode_length=config.episode_length)
    obs_dim = int(env.observation_space.shape[0])
    act_dim = int(env.action_space.shape[0])
    # A pixel reward model sees frames of the training env; the policy still acts on state.
    frames = pixel_envs.frame_shape(config.task, config.pixels.size) if pixels else None
    agent = SACAgent(obs_dim, act_dim, config.sac, device=device, generator=torch_generator(config.seed, "sac", device=device))
    capture_state, sim_state_dim = _human_state_capture(config, env)
    parts = LoopComponents(
        config=config,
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
        parts.entropy = StateEntropyReward(k=StateEntropyConfig().k, device=device)
        preference = preference_parts(config, run_dir, resume, obs_dim, act_dim, env.episode_length, device, parts.rngs, frames)
        parts.reward_model, parts.reward_trainer = preference.reward_model, preference.reward_trainer
        parts.teacher, parts.sampler, parts.preferences = preference.teacher, preference.sampler, preference.preferences
        parts.hooks.extend(preference.hooks)
        parts.bonus = preference.bonus
        if config.reward_trainer == "mrn":
            parts.bilevel = BilevelUpdate(config.mrn, config.pebble, config.sac, parts.reward_model, preference.reward_trainer, parts.preferences)
    return parts


@dataclass
class PreferenceParts:
    """The preference-learning components PEBBLE and PrefPPO share."""

    reward_model: RewardEnsemble
    reward_trainer: RewardTrainer
    teacher: Teacher
    sampler: QuerySampler
    preferences: PreferenceDataset
    hooks: list[LoopHook]
    bonus: RuneBonus | None


def preference_parts(
    config: RunConfig,
    run_dir: RunDirectory,
    resume: bool,
    obs_dim: int,
    act_dim: int,
    episode_length: int,
    device: torch.device,
    rngs: dict[str, np.random.Generator],
    frames: tuple[int, int, int] | None = None,
) -> PreferenceParts:
    """Reward ensemble and trainer, teacher, sampler, the hooks (REED, the reward probe), RUNE's
    bonus and the durable preference log (reopened on resume), seeded from the run seed."""
    pebble = config.pebble
    reward_model = RewardEnsemble(
        frames or obs_dim, act_dim, config.reward, device=device, generator=torch_generator(config.seed, "reward", device=device)
    )
    hooks: list[LoopHook] = []
    if config.aux_task is not None:
        from reedrl.reed.task import REEDHook

        assert config.aux_objective is not None
        hooks.append(
            REEDHook(
                config.reed, config.aux_objective, reward_model, torch_generator(config.seed, "reed", device=device),
                task=config.aux_task,
            )
        )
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

        hooks.append(QueryRecorder.for_run(config, run_dir.path, window=getattr(reward_trainer, "window", 0)))
    return PreferenceParts(
        reward_model=reward_model,
        reward_trainer=reward_trainer,
        teacher=_make_run_teacher(config, run_dir, episode_length),
        sampler=make_sampler(pebble.sampler, candidate_multiplier=pebble.candidate_multiplier),
        preferences=preferences,
        hooks=hooks,
        bonus=RuneBonus(config.rune) if config.bonus == "rune" else None,
    )


# ---------------------------------------------------------------------- the human teacher
def _make_run_teacher(config: RunConfig, run_dir: RunDirectory, episode_length: int) -> Teacher:
    """The run's teacher: a B-Pref synthetic preset, or a person in the browser (``human``)."""
    pebble = config.pebble
    if pebble.teacher == HUMAN_TEACHER:
        from reedrl.human.teacher import HumanTeacher

        return HumanTeacher.for_run(config, run_dir.path)
    return make_teacher(
        pebble.teacher, segment_length=pebble.segment_length, episode_length=episode_length,
        seed=derive_seed(config.seed, "teacher"), **pebble.teacher_overrides,
    )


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


def build_ppo_components(config: RunConfig, run_dir: RunDirectory, resume: bool) -> PrefPPOComponents:
    """The PPO loop's components (``algo=ppo|prefppo``); seeding happens here and only here."""
    device = resolve_device(config.device)
    if config.threads:
        torch.set_num_threads(config.threads)
    envs = make_vector_env(config)
    eval_env = make_env(config.task, seed=derive_seed(config.seed, "env"), episode_length=config.episode_length)
    obs_dim = int(envs.single_observation_space.shape[0])
    act_dim = int(envs.single_action_space.shape[0])
    agent = PPOAgent(obs_dim, act_dim, config.ppo, device=device, generator=torch_generator(config.seed, "ppo", device=device))
    capture_state, sim_state_dim = _human_state_capture(config, eval_env)
    parts = PrefPPOComponents(
        config=config,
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
        parts.entropy = StateEntropyReward(k=StateEntropyConfig().k, device=device)
        parts.phase_states = PhaseStates(obs_dim)
        preference = preference_parts(config, run_dir, resume, obs_dim, act_dim, eval_env.episode_length, device, parts.rngs)
        parts.reward_model, parts.reward_trainer = preference.reward_model, preference.reward_trainer
        parts.teacher, parts.sampler, parts.preferences = preference.teacher, preference.sampler, preference.preferences
        parts.hooks.extend(preference.hooks)
        parts.bonus = preference.bonus
    return parts


def _component_states(parts: LoopComponents | PrefPPOComponents, state: LoopState | PrefPPOState) -> dict[str, Any]:
    out: dict[str, Any] = {
        "loop": copy.deepcopy(vars(state)),
        "agent": parts.agent.state_dict(),
        "rngs": {name: rng.bit_generator.state for name, rng in parts.rngs.items()},
        "hooks": [h.state_dict() for h in parts.hooks],
    }
    if isinstance(parts, PrefPPOComponents):
        out["obs_normalizer"] = parts.obs_normalizer.state_dict()
        if parts.phase_states is not None:
            out["phase_states"] = parts.phase_states.state_dict()
    if parts.learns_reward:
        assert parts.entropy and parts.reward_model and parts.reward_trainer and parts.teacher
        out["entropy"] = parts.entropy.state_dict()
        out["reward_model"] = parts.reward_model.state_dict()
        out["reward_trainer"] = parts.reward_trainer.state_dict()
        out["teacher"] = parts.teacher.state_dict()
    return out


def _restore(parts: LoopComponents | PrefPPOComponents, saved: dict[str, Any]) -> LoopState | PrefPPOState:
    parts.agent.load_state_dict(saved["agent"])
    for name, rng_state in saved["rngs"].items():
        parts.rngs[name].bit_generator.state = rng_state
    for hook, hook_state in zip(parts.hooks, saved["hooks"], strict=True):
        hook.load_state_dict(hook_state)
    if parts.learns_reward:
        assert parts.entropy and parts.reward_model and parts.reward_trainer and parts.teacher
        parts.entropy.load_state_dict(saved["entropy"])
        parts.reward_model.load_state_dict(saved["reward_model"])
        parts.reward_trainer.load_state_dict(saved["reward_trainer"])
        parts.teacher.load_state_dict(saved["teacher"])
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


def train(run_dir: RunDirectory, resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Train (or resume) the run in ``run_dir``; returns the summary written to ``summary.json``."""
    config = run_dir.config
    parts: LoopComponents | PrefPPOComponents
    state: LoopState | PrefPPOState
    if config.uses_ppo:
        parts, state = build_ppo_components(config, run_dir, resume), PrefPPOState()
    else:
        parts, state = build_components(config, run_dir, resume), LoopState()
    if resume:
        checkpoint = run_dir.latest_checkpoint()
        if checkpoint is not None:
            try:
                saved = torch.load(checkpoint / "state.pt", map_location=parts.device, weights_only=False)
                parts.buffer = ReplayBuffer.load(checkpoint / "buffer")
                if isinstance(parts, LoopComponents) and (parts.buffer.bonuses is not None) != (config.bonus != "none"):
                    raise ValueError(f"its buffer {'has' if parts.buffer.bonuses is not None else 'lacks'} "
                                     f"reward bonuses but the config says bonus={config.bonus}")
                state = _restore(parts, saved)
            except (OSError, KeyError, RuntimeError, ValueError, EOFError) as exc:
                raise RunDirectoryError(f"cannot resume {run_dir.path}: checkpoint {checkpoint} is unreadable ({exc})") from None
        for filename in ("eval.csv", "episodes.csv"):
            run_dir.truncate_csv(filename, state.step)
        # The sessions the checkpoint holds keep their rows; a session at the checkpoint's step
        # runs again only if it came after the checkpoint (PEBBLE's; PrefPPO's comes before).
        for filename in ("sessions.csv", PROBE_FILE):
            run_dir.truncate_csv(filename, sessions=state.sessions)

    sitting = run_dir.record_sitting(state.step, resume)
    logger = RunLogger(run_dir.path, purge_step=state.step if resume else None)
    probe = next((h for h in parts.hooks if isinstance(h, RewardProbe)), None)
    bar = _Progress(config, state.step, progress)
    wall_start = time.perf_counter()

    metaworld = config.task.startswith("metaworld/")

    def on_event(event: str, s: Any, data: dict[str, Any]) -> None:
        if event == "step":
            bar.update(s)
        elif event == "update":  # the loop emits it every UPDATE_LOG_EVERY steps
            logger.scalars({k: float(v) for k, v in data.items()}, s.step)
        elif event == "episode":
            logger.row("episodes.csv", {"step": s.step, "episode": s.episode, "return": data["episode_return"], "success": data["episode_success"]})
            logger.scalars({"train/episode_return": data["episode_return"]}, s.step)
        elif event == "session":
            logger.scalars(data, s.step)
            logger.row("sessions.csv", {"step": s.step, "session": s.sessions - 1, **data})  # 0-based, as the preference log
            if probe is not None and probe.latest is not None:
                logger.row(PROBE_FILE, probe.row(s.step, s.sessions - 1))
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
            logger.row("eval.csv", row)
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
        for closing in (parts.teacher, *getattr(parts, "hooks", ())):
            if (close := getattr(closing, "close", None)) is not None:
                close()  # the human teacher's labelling server, the query recorder's store
    if parts.reward_model is not None:
        save_reward_model(run_dir.path, parts.reward_model)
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
    run_dir.write_summary(summary)
    return summary


def default_run_name(config: RunConfig) -> str:
    """Short, stable run name: ``walker-walk-pebble-s0`` (``walker-walk-sac-reuse-s0`` for reward reuse)."""
    task = config.task.split("/", 1)[1]
    algo = f"{config.algo}-reuse" if config.reward_from is not None else config.algo
    return f"{task}-{algo}-s{config.seed}"


def new_run(config: RunConfig, out: Path, name: str | None = None) -> RunDirectory:
    try:
        run_dir = RunDirectory.create(Path(out) / (name or default_run_name(config)), config)
    except OSError as exc:  # a parent that is a file, read-only, a missing device, ...
        raise RunDirectoryError(f"--out {out}: cannot create the run folder there ({exc.strerror or exc})") from None
    if config.reward_from is not None:
        write_reward_source(run_dir.path, config)
    return run_dir


def check_components(config: RunConfig) -> None:
    """Fail (before anything is written) on names or values the components would reject."""
    resolve_device(config.device)
    if config.reward_from is not None:
        check_reward_source(config)
    if config.renders_frames:
        pixel_envs.frame_shape(config.task, config.pixels.size)  # suites without frames (toy) fail here
    if config.learns_reward:
        pebble = config.pebble
        episode_length = make_env(config.task, seed=0, episode_length=config.episode_length).episode_length
        # The first session draws its segments from complete episodes.
        if config.algo == "pebble" and pebble.first_session_step < episode_length:
            raise ConfigError(
                f"pebble.num_seed_steps + pebble.num_unsup_steps = {pebble.first_session_step}: the first feedback "
                f"session needs a complete episode ({episode_length} steps on {config.task}) before it"
            )
        if config.stored_segment_length > episode_length:
            raise ConfigError(
                f"pebble.segment_length + 2 * surf.window = {config.stored_segment_length}: SURF's stored segments must fit "
                f"in an episode ({episode_length} steps on {config.task})"
            )
        first, _ = feedback_schedule(config)
        if config.algo == "prefppo" and first // config.prefppo.num_envs < episode_length:
            raise ConfigError(
                f"prefppo.unsup_steps={config.prefppo.unsup_steps}: the first feedback session (step {first}, "
                f"{first // config.prefppo.num_envs} steps per env) needs a complete episode ({episode_length} steps) before it"
            )
        if pebble.teacher not in (*TEACHER_PRESETS, HUMAN_TEACHER):
            raise UnknownNameError("teacher", pebble.teacher, [*TEACHER_PRESETS, HUMAN_TEACHER])
        if pebble.teacher == HUMAN_TEACHER:
            from reedrl.human.teacher import check_human

            check_human(config.task, config.algo, config.human, resolve_vector_env(config))
        else:
            if config.human.record:
                from reedrl.human.teacher import check_states

                check_states(config.task, config.algo, resolve_vector_env(config), "human.record=true")
            make_teacher(
                pebble.teacher,
                segment_length=pebble.segment_length,
                episode_length=episode_length,
                seed=0,
                **pebble.teacher_overrides,
            )
        make_sampler(pebble.sampler, candidate_multiplier=pebble.candidate_multiplier)
