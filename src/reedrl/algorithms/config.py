"""Configuration of the PEBBLE preference-learning schedule (SPEC.md, "PEBBLE (SAC)")."""

from __future__ import annotations

from dataclasses import dataclass, field

from reedrl.errors import ConfigError


@dataclass(frozen=True)
class PebbleConfig:
    """When and how feedback is asked for; used by ``algo=pebble``. ``algo=sac`` reads only
    ``num_seed_steps`` (its random-action warm-up); every other field is ignored by it."""

    num_seed_steps: int = 1000
    """Uniform-random actions at the start, for ``algo=sac`` too (SPEC.md / B-Pref ``num_seed_steps``)."""
    num_unsup_steps: int = 9000
    """Unsupervised state-entropy exploration after the seed steps (paper Sec. 5: 9000)."""
    feedback: int = 500
    """Total query budget (skipped queries count against it). Paper Table 1 headline: 500 DMC, 10k MetaWorld."""
    feedback_requested: int | None = None
    """The paper's amount a preset asked for when the schedule can spend only ``feedback``
    (MetaWorld: 98 sessions of M fit in 500k steps; set by ``resolve_config`` with a
    :class:`~reedrl.errors.BudgetWarning`); None when ``feedback`` is what was asked."""
    queries_per_session: int = 50
    """M, queries per feedback session; the presets set it from the paper's budget/M table (Table 4)."""
    session_every: int = 20_000
    """K, environment steps between feedback sessions (paper Table 4: 20k walker/cheetah)."""
    segment_length: int = 50
    """l, steps per queried segment (paper Table 4: 50 DMC, 25 MetaWorld)."""
    teacher: str = "oracle"
    """B-Pref synthetic teacher preset (paper Table 1: oracle)."""
    teacher_overrides: dict[str, float] = field(default_factory=dict)
    """Teacher scalars overriding the preset (beta, gamma, eps_mistake, eps_skip, eps_equal)."""
    sampler: str = "disagreement"
    """Query sampler (paper Appendix A: disagreement sampling for all experiments)."""
    candidate_multiplier: int = 10
    """Candidates drawn per query for uncertainty samplers (B-Pref ``large_batch`` = 10)."""
    reset_updates: int = 100
    """Extra SAC updates right after the critic reset (B-Pref ``reset_update``)."""
    recent_episodes: int = 100
    """Segments are drawn from this many most recent episodes (B-Pref's PEBBLE keeps the last
    100); 0: every stored episode (B-Pref's PrefPPO, whose ``add_data_batch`` never trims;
    ``--profile bpref --algo prefppo`` sets it)."""
    reference_episodes: int = 10
    """The teacher's adaptive thresholds use the mean return of this many last episodes (B-Pref)."""
    reward_probe_size: int = 512
    """Transitions in the reward-stability probe (ours; paper App. H.1 measures the whole
    buffer, a fixed uniform sample of it estimates the same variance). 0 disables it."""
    relabel_chunk: int = 65_536
    """Transitions per chunk when relabelling the buffer with r_hat."""

    def __post_init__(self) -> None:
        for name in ("feedback", "queries_per_session", "session_every", "segment_length", "candidate_multiplier"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"pebble.{name} must be positive, got {getattr(self, name)}")
        for name in ("num_seed_steps", "num_unsup_steps", "reset_updates", "reward_probe_size", "recent_episodes"):
            if getattr(self, name) < 0:
                raise ConfigError(f"pebble.{name} must be >= 0, got {getattr(self, name)}")
        if self.feedback < self.queries_per_session:
            raise ConfigError(
                f"pebble.feedback={self.feedback} is smaller than one session "
                f"(pebble.queries_per_session={self.queries_per_session})"
            )

    @property
    def first_session_step(self) -> int:
        """Environment step at which the unsupervised phase ends and the first session runs."""
        return self.num_seed_steps + self.num_unsup_steps


VECTOR_ENVS = ("auto", "sync", "async", "sharded")


@dataclass(frozen=True)
class PrefPPOConfig:
    """Vector envs and the unsupervised phase of ``algo=ppo`` and ``algo=prefppo``
    (BASELINES.md section 3). The query schedule (budget, M, K, segments, teacher, sampler) is
    ``pebble.*``, shared with PEBBLE; ``ppo.*`` is the agent. ``algo=ppo`` reads ``num_envs``,
    ``normalize_obs``, ``clip_obs`` and ``vector_env`` only."""

    num_envs: int = 32
    """Environments stepped together (Paper T3 PPO "envs per worker": 32 walker; the presets set
    16 cheetah and quadruped, 8 MetaWorld)."""
    unsup_steps: int = 32_000
    """Environment steps (summed over envs) of the state-entropy phase (B-Pref ``unsuper_step``)."""
    relabel_rollout: bool = False
    """Relabel a rollout with the newest r_hat before GAE when a session ran after it was
    collected (ours; B-Pref keeps the r_hat of collection and never relabels)."""
    sessions_at_episode_ends: bool = False
    """B-Pref's session timing (``--profile bpref`` sets it): after the first, a session is
    considered only after a rollout in which some env ended an episode, once K steps have passed
    since the previous session (B-Pref's collect_rollouts learns the reward inside ``if num_dones
    > 0`` when ``num_interactions >= thres_interaction``, and resets the count). False (ours):
    session i at the first rollout boundary at or after ``first + i K``. With DMC's 1000-step
    episodes and 32 envs of 500-step rollouts an env ends an episode every 32k steps, so the
    paper's K of 24k for cheetah becomes 32k."""
    normalize_obs: bool = True
    """Running mean/std normalisation of the policy's observations (B-Pref ``VecNormalize``,
    ``norm_reward=False``); the reward model and the stored segments keep raw observations
    unless ``reward_normalized_obs``."""
    reward_normalized_obs: bool = False
    """The reward model scores, and the query segments and REED store, the policy's normalised
    observations, each with the statistics of its own step (B-Pref: ``r_hat_batch`` and
    ``add_data_batch`` get ``self._last_obs`` of its ``VecNormalize``; ``--profile bpref`` sets
    it). False (ours, BASELINES.md section 3): raw observations, which keep one meaning for the
    whole run; the state-entropy reward of the unsupervised phase is on raw states either way
    (B-Pref: ``get_original_obs``)."""
    clip_obs: float = 10.0
    """Normalised observations are clipped to +-clip_obs (SB3 ``VecNormalize`` default)."""
    vector_env: str = "auto"
    """``sync`` (gymnasium's, one process; measured faster than ``async`` on 2 cores: 1,756
    against 1,428 walker steps/s at 32 envs), ``async`` (gymnasium's, a process per env),
    ``sharded`` (:class:`reedrl.envs.sharded.ShardedVectorEnv`: ``env_workers`` processes,
    each stepping a shard of the envs; the same episodes as ``sync``) or ``auto`` (the default:
    ``sharded`` for a DMC or MetaWorld task when the run has 2 or more torch threads and needs no
    simulator states (``pebble.teacher=human``, ``human.record``), else ``sync``; see
    :func:`reedrl.runs.train.resolve_vector_env`). The whole PPO loop on walker at 2
    threads ran at 1.45x Stable-Baselines3's with ``sharded`` (README, PrefPPO speed); a run
    given one thread (a sweep's) keeps to one core with ``sync``."""
    env_workers: int = 2
    """Worker processes of ``vector_env=sharded`` (one per core of the 2-core target machine)."""

    def __post_init__(self) -> None:
        if not isinstance(self.env_workers, int) or isinstance(self.env_workers, bool) or self.env_workers < 1:
            raise ConfigError(f"prefppo.env_workers must be a positive integer, got {self.env_workers!r}")
        for name in ("num_envs", "unsup_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < (1 if name == "num_envs" else 0):
                raise ConfigError(f"prefppo.{name} must be an integer >= {1 if name == 'num_envs' else 0}, got {value!r}")
        if not self.clip_obs > 0:
            raise ConfigError(f"prefppo.clip_obs must be > 0, got {self.clip_obs}")
        if self.vector_env not in VECTOR_ENVS:
            raise ConfigError(f"prefppo.vector_env {self.vector_env!r}; valid choices: {', '.join(VECTOR_ENVS)}")
