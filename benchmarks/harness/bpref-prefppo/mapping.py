"""reedrl ``--profile bpref --algo prefppo`` settings -> B-Pref ``train_PrefPPO.py`` flags, in one place.

``CPU_MINI`` holds the values reedrl resolves for cpu-mini's PrefPPO method at the bpref profile
(``benchmarks/protocols/cpu-mini-prefppo-bpref.yaml``; the same as ``reedrl train walker-walk
--algo prefppo --profile bpref --teacher oracle --feedback 50 --set steps=192000 --set
eval_every=32000 --set eval_episodes=5 --set pebble.session_every=16000 --set
prefppo.vector_env=sync --print-config``), every field its PrefPPO loop reads, under reedrl's own
names. ``bpref_flags`` turns them into B-Pref's argparse flags (its scripts' form);
``HARD_CODED`` lists what B-Pref fixes in code rather than in a flag, ``FIXED`` what reedrl fixes
in code, and ``NOT_MAPPED`` every other field of a reedrl config.json with the reason it has no
B-Pref counterpart. ``effective_settings`` (bpref_prefppo.py) reads every mapped value back from
the built B-Pref objects under the reedrl field name, so compare.py can check a B-Pref run
against each reedrl run's config.json field by field.
"""

from __future__ import annotations

CPU_MINI: dict[str, object] = {
    "algo": "prefppo",
    "task": "dmc/walker-walk",
    "steps": 192_000,
    "eval_every": 32_000,
    "eval_episodes": 5,
    "episode_length": None,  # the task's: 1000 on DMC
    "env_kwargs": {},
    "aux": "none",
    "bonus": "none",
    "reward_from": None,
    "reward_trainer": "bt",
    "device": "auto",
    # PPO (ppo.*)
    "ppo.learning_rate": 5e-5,
    "ppo.n_steps": 500,
    "ppo.batch_size": 64,
    "ppo.n_epochs": 20,
    "ppo.unsuper_n_epochs": 50,
    "ppo.gamma": 0.99,
    "ppo.gae_lambda": 0.92,
    "ppo.clip_range": 0.4,
    "ppo.clip_decay": True,
    "ppo.ent_coef": 0.0,
    "ppo.vf_coef": 0.5,
    "ppo.max_grad_norm": 0.5,
    "ppo.adam_eps": 1e-5,
    "ppo.hidden_units": 256,
    "ppo.hidden_layers": 3,
    "ppo.log_std_init": 0.0,
    "ppo.use_sde": True,
    "ppo.sde_sample_freq": 4,
    "ppo.truncation_as_terminal": True,
    "ppo.normalize_advantage": True,
    # PrefPPO's loop (prefppo.*)
    "prefppo.num_envs": 32,
    "prefppo.unsup_steps": 32_000,
    "prefppo.relabel_rollout": False,
    "prefppo.sessions_at_episode_ends": True,
    "prefppo.normalize_obs": True,
    "prefppo.reward_normalized_obs": True,
    "prefppo.clip_obs": 10.0,
    "prefppo.vector_env": "sync",
    # the preference schedule (pebble.*, shared with PEBBLE)
    "pebble.feedback": 50,
    "pebble.queries_per_session": 5,
    "pebble.session_every": 16_000,
    "pebble.segment_length": 50,
    "pebble.sampler": "disagreement",
    "pebble.candidate_multiplier": 10,
    "pebble.teacher": "oracle",
    "pebble.teacher_overrides": {},
    "pebble.recent_episodes": 0,
    "pebble.reference_episodes": 100,
    # the reward model (reward.*)
    "reward.network": "base",
    "reward.obs": "state",
    "reward.ensemble_size": 3,
    "reward.hidden_units": 256,
    "reward.hidden_layers": 3,
    "reward.negative_slope": 0.01,
    "reward.lr": 3e-4,
    "reward.betas": [0.9, 0.999],
    "reward.weight_decay": 0.0,
    "reward.max_epochs": 100,
    "reward.stop_accuracy": 0.97,
    "reward.label_margin": 0.0,
    "reward.batch_size": 128,
    "reward.micro_batch_size": None,
}

# B-Pref's query samplers (learn_reward's feed_type; 3-5, PEBBLE's k-center ones, raise there)
FEED_TYPE = {"uniform": 0, "disagreement": 1, "entropy": 2}

# B-Pref's teacher scalars (its scripts/*/<teacher>/run_PrefPPO.sh) by reedrl's preset names
TEACHERS = {
    "oracle": dict(teacher_beta=-1, teacher_gamma=1, teacher_eps_mistake=0, teacher_eps_skip=0, teacher_eps_equal=0),
    "mistake": dict(teacher_beta=-1, teacher_gamma=1, teacher_eps_mistake=0.1, teacher_eps_skip=0, teacher_eps_equal=0),
    "noisy": dict(teacher_beta=1, teacher_gamma=1, teacher_eps_mistake=0, teacher_eps_skip=0, teacher_eps_equal=0),
    "skip": dict(teacher_beta=-1, teacher_gamma=1, teacher_eps_mistake=0, teacher_eps_skip=0.1, teacher_eps_equal=0),
    "myopic": dict(teacher_beta=-1, teacher_gamma=0.9, teacher_eps_mistake=0, teacher_eps_skip=0, teacher_eps_equal=0),
    "equal": dict(teacher_beta=-1, teacher_gamma=1, teacher_eps_mistake=0, teacher_eps_skip=0, teacher_eps_equal=0.1),
}

# reedrl field -> train_PrefPPO.py flag (its argparse dest with dashes), for the values passed as flags
FLAGS: dict[str, str] = {
    "steps": "total-timesteps",
    "prefppo.num_envs": "n-envs",
    "ppo.n_steps": "n-steps",
    "ppo.learning_rate": "lr",
    "ppo.batch_size": "batch-size",
    "ppo.ent_coef": "ent-coef",
    "ppo.hidden_units": "hidden-dim",
    "ppo.hidden_layers": "num-layer",
    "ppo.use_sde": "use-sde",
    "ppo.sde_sample_freq": "sde-freq",
    "ppo.gae_lambda": "gae-lambda",
    "ppo.clip_range": "clip-init",
    "ppo.n_epochs": "n-epochs",
    "prefppo.normalize_obs": "normalize",
    "prefppo.unsup_steps": "unsuper-step",
    "ppo.unsuper_n_epochs": "unsuper-n-epochs",
    "reward.lr": "re-lr",
    "pebble.segment_length": "re-segment",
    "pebble.session_every": "re-num-interaction",
    "pebble.queries_per_session": "re-batch",
    "reward.max_epochs": "re-update",
    "pebble.sampler": "re-feed-type",
    "pebble.candidate_multiplier": "re-large-batch",
    "pebble.feedback": "re-max-feed",
}

# What B-Pref fixes in code (no flag), each read back from the built objects by effective_settings
HARD_CODED: dict[str, str] = {
    "ppo.clip_decay": "train_PrefPPO.py: clip_range = linear_schedule(--clip-init), always decaying",
    "ppo.gamma": "PPO_REWARD(gamma=0.99) default",
    "ppo.vf_coef": "PPO_REWARD(vf_coef=0.5) default",
    "ppo.max_grad_norm": "PPO_REWARD(max_grad_norm=0.5) default",
    "ppo.adam_eps": "ActorCriticPolicy: optimizer_kwargs eps=1e-5",
    "ppo.log_std_init": "ActorCriticPolicy(log_std_init=0.0) default",
    "ppo.truncation_as_terminal": "SB3 0.x RolloutBuffer: dones stop GAE, TimeLimit.truncated never read",
    "ppo.normalize_advantage": "PPO_REWARD.train: (A - mean) / (std + 1e-8) per minibatch",
    "prefppo.clip_obs": "VecNormalize(clip_obs=10.0) default",
    "prefppo.vector_env": "make_vec_dmcontrol_env: DummyVecEnv (one process, envs stepped in turn)",
    "prefppo.relabel_rollout": "collect_rollouts: rollout_buffer.add(pred_reward) of collection, never rescored",
    "prefppo.sessions_at_episode_ends": "collect_rollouts: learn_reward inside `if num_dones > 0`, num_interactions reset",
    "prefppo.reward_normalized_obs": "collect_rollouts: obsact from self._last_obs (VecNormalize-d)",
    "pebble.recent_episodes": "RewardModel.add_data_batch appends every episode, never trims (0 = all)",
    "pebble.reference_episodes": "BaseAlgorithm._setup_learn: ep_info_buffer = deque(maxlen=100)",
    "pebble.teacher_overrides": "teacher flags only (none beyond the preset's)",
    "reward.ensemble_size": "RewardModel(ensemble_size=3) default",
    "reward.hidden_units": "reward_model.gen_net(H=256)",
    "reward.hidden_layers": "reward_model.gen_net(n_layers=3)",
    "reward.negative_slope": "nn.LeakyReLU() default 0.01",
    "reward.betas": "torch.optim.Adam default betas in construct_ensemble",
    "reward.weight_decay": "torch.optim.Adam default 0",
    "reward.stop_accuracy": "learn_reward: 'if total_acc > 0.97: break'",
    "reward.label_margin": "RewardModel(label_margin=0.0) default",
    "reward.batch_size": "RewardModel.train_batch_size = 128",
    "reward.micro_batch_size": "train_reward: one forward per minibatch (null: the same)",
    "reward_trainer": "learn_reward: train_reward (cross-entropy = Bradley-Terry) unless teacher_eps_equal > 0",
    "episode_length": "train_PrefPPO.py max_ep_len = 1000 (DMC), dmc2gym episode_length 1000",
    "device": "PPO_REWARD(device='auto'): the CPU here; reward_model.device set to 'cpu' by the harness",
}

# What reedrl fixes in code (no config field), against B-Pref's value read back from its objects
FIXED: dict[str, tuple[object, str]] = {
    "reward.output": ("tanh", "reedrl base reward net: final tanh (train_PrefPPO.py --re-act tanh)"),
    "state_entropy.k": (5, "reedrl StateEntropyConfig.k (EntReplayBuffer.compute_state_entropy k=5)"),
    "ppo.activation": (["Tanh"], "reedrl PPO MLPs: tanh (SB3 ActorCriticPolicy activation_fn=nn.Tanh)"),
    "ppo.ortho_init": (True, "reedrl: SB3's orthogonal init gains (sqrt 2, 0.01 policy head, 1 value head)"),
    "ppo.clip_range_vf": (None, "reedrl PPO: no value clipping"),
    "ppo.target_kl": (None, "reedrl PPO: no KL early stop"),
    "prefppo.entropy_obs": ("raw", "reedrl: the unsupervised k-NN entropy on raw states (B-Pref get_original_obs)"),
    "prefppo.value_reset": ("value_net", "reedrl reset_value_head: the final value layer only (B-Pref reset_value)"),
    "pebble.first_session_uniform": (True, "reedrl: the first session samples uniformly"),
}

# Every other field of a reedrl config.json (exact names or prefixes ending in '.'), with the
# reason it has no B-Pref setting here; compare.py lists any field found in none of these tables.
NOT_MAPPED: dict[str, str] = {
    "seed": "same number on both sides (--seed), but the RNG streams differ: seeds are not paired",
    "threads": "torch threads (THREADS on the B-Pref side): float summation order only",
    "label": "the run's name in reports",
    "checkpoint_every": "reedrl's checkpoints (B-Pref's loop cannot resume); no effect on the run",
    "replay_capacity": "PrefPPO's transition store (null = steps rows, every transition); B-Pref's RewardModel keeps every episode too",
    "ppo.gradient": "how reedrl computes the minibatch gradient (analytic/autograd, equal up to rounding; gSDE uses autograd)",
    "prefppo.env_workers": "processes of vector_env=sharded only (here sync)",
    "pebble.num_seed_steps": "PEBBLE's (SAC loop) random warm-up; PrefPPO does not read it",
    "pebble.num_unsup_steps": "PEBBLE's unsupervised phase; PrefPPO's is prefppo.unsup_steps",
    "pebble.reset_updates": "PEBBLE's critic reset updates; PrefPPO does not read it",
    "pebble.feedback_requested": "a record of the amount a preset asked for (null: none was cut); no effect",
    "pebble.relabel_chunk": "rows per relabel forward pass (engineering)",
    "pebble.reward_probe_size": "reedrl's reward-stability probe (logging)",
    "reward.predict_chunk_size": "rows per r_hat forward pass (engineering)",
    "reward.frame_chunk_size": "pixel reward models only (engineering)",
    "reward.action_embed_size": "SAF reward network only (reward.network base)",
    "reward.state_embed_size": "SAF reward network only (reward.network base)",
    "reward.image_channels": "image reward network only (reward.obs state)",
    "reward.normalize_frames": "image reward network only (reward.obs state)",
    "sac.": "SAC's: not read by algo=prefppo",
    "reed.": "REED's: read only with aux=reed-* (here none)",
    "rune.": "RUNE's: read only with bonus=rune (here none)",
    "surf.": "SURF's: read only with reward_trainer=surf (here bt)",
    "mrn.": "MRN's: read only with reward_trainer=mrn (here bt; SAC only)",
    "human.": "human teachers and clip recording only (teacher oracle)",
    "pixels.": "pixel observations only (reward.obs state)",
}

INFO_ONLY = {"threads", "device"}
"""Mapped fields compare.py reports without failing: no effect on the algorithm."""

TORCH_DEFAULT_SEED = 67280421310721
"""torch's default CPU generator seed up to B-Pref's torch 1.4 (c10 ``default_rng_seed_val``),
set before train_PrefPPO.py runs: its RewardModel is built before the script's seeding."""

HARNESS_WRITTEN = {
    "stable_baselines3/version.txt": "read by the fork's __init__, not in B-Pref's repository: run.sh writes a placeholder",
}
"""Files run.sh writes into the temporary source copy (not B-Pref's; left out of its hashes)."""


def not_mapped_reason(field: str) -> str | None:
    if field in NOT_MAPPED:
        return NOT_MAPPED[field]
    for key, reason in NOT_MAPPED.items():
        if key.endswith(".") and field.startswith(key):
            return reason
    return None


def bpref_task(task: str) -> str:
    """reedrl 'dmc/walker-walk' -> B-Pref env 'walker_walk'."""
    suite, _, name = task.rpartition("/")
    if suite not in ("", "dmc"):
        raise ValueError(f"only DMC tasks are wired here, got {task!r}")
    return name.replace("-", "_")


def eval_env_seed(seed: int) -> int:
    """dm_control seed of the harness's evaluation env: outside B-Pref's training envs' seed .. seed + n_envs - 1."""
    return int(seed) + 100_000


def check_mappable(v: dict) -> None:
    """Refuse values B-Pref's train_PrefPPO.py cannot express (with the reason)."""
    fixed = {
        "algo": ("prefppo", "the harness runs train_PrefPPO.py"),
        "aux": ("none", "train_PrefPPO.py has no auxiliary task"),
        "bonus": ("none", "train_PrefPPO.py has no RUNE bonus"),
        "reward_from": (None, "train_PrefPPO.py always learns its reward"),
        "reward_trainer": ("bt", "B-Pref trains the Bradley-Terry cross-entropy"),
        "reward.network": ("base", "B-Pref has only the base reward network"),
        "reward.obs": ("state", "state observations only"),
        "episode_length": (None, "B-Pref's DMC episodes are 1000 steps"),
        "ppo.clip_decay": (True, "train_PrefPPO.py always decays the clip linearly"),
        "ppo.gamma": (0.99, "hard-coded in PPO_REWARD"),
        "ppo.vf_coef": (0.5, "hard-coded in PPO_REWARD"),
        "ppo.max_grad_norm": (0.5, "hard-coded in PPO_REWARD"),
        "ppo.adam_eps": (1e-5, "hard-coded in ActorCriticPolicy"),
        "ppo.log_std_init": (0.0, "hard-coded in ActorCriticPolicy"),
        "ppo.truncation_as_terminal": (True, "B-Pref's SB3 fork never bootstraps at the time limit"),
        "ppo.normalize_advantage": (True, "always in PPO_REWARD.train"),
        "prefppo.relabel_rollout": (False, "B-Pref never relabels a rollout"),
        "prefppo.sessions_at_episode_ends": (True, "B-Pref's session timing"),
        "prefppo.reward_normalized_obs": (True, "B-Pref's reward sees VecNormalize-d observations"),
        "prefppo.clip_obs": (10.0, "VecNormalize default"),
        "pebble.recent_episodes": (0, "add_data_batch keeps every episode"),
        "pebble.reference_episodes": (100, "SB3's ep_info_buffer of 100 episodes"),
        "pebble.teacher_overrides": ({}, "only the teacher presets' flags"),
        "reward.ensemble_size": (3, "RewardModel default"),
        "reward.hidden_units": (256, "gen_net(H=256)"),
        "reward.hidden_layers": (3, "gen_net(n_layers=3)"),
        "reward.negative_slope": (0.01, "nn.LeakyReLU default"),
        "reward.betas": ([0.9, 0.999], "Adam default"),
        "reward.weight_decay": (0.0, "Adam default"),
        "reward.stop_accuracy": (0.97, "learn_reward's 0.97"),
        "reward.label_margin": (0.0, "RewardModel default"),
        "reward.batch_size": (128, "RewardModel.train_batch_size"),
    }
    problems = []
    for key, (want, why) in fixed.items():
        got = v.get(key)
        if isinstance(want, list):
            ok = isinstance(got, (list, tuple)) and [float(x) for x in got] == want
        elif isinstance(want, float):
            ok = isinstance(got, (int, float)) and not isinstance(got, bool) and abs(float(got) - want) < 1e-12
        else:
            ok = got == want
        if not ok:
            problems.append(f"{key}={got!r} (B-Pref: {want!r}: {why})")
    if str(v["pebble.sampler"]) not in FEED_TYPE:
        problems.append(f"pebble.sampler={v['pebble.sampler']!r} (train_PrefPPO.py: {', '.join(FEED_TYPE)})")
    if str(v["pebble.teacher"]) not in TEACHERS:
        problems.append(f"pebble.teacher={v['pebble.teacher']!r} (B-Pref's scripts: {', '.join(TEACHERS)})")
    if v.get("prefppo.vector_env") not in ("sync", "auto"):
        problems.append(f"prefppo.vector_env={v.get('prefppo.vector_env')!r} (B-Pref: DummyVecEnv, i.e. sync)")
    if problems:
        raise SystemExit("bpref_prefppo.py: settings B-Pref's PrefPPO cannot take:\n  " + "\n  ".join(problems))


def _flag_value(value: object) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    return repr(value) if isinstance(value, float) else str(value)


def bpref_flags(values: dict, seed: int, logdir: str) -> list[str]:
    """train_PrefPPO.py's argv (its run_PrefPPO.sh form) that reproduces ``values`` (reedrl fields)."""
    v = values
    out = ["--env", bpref_task(str(v["task"])), "--seed", str(int(seed)), "--tensorboard-log", logdir]
    for field, flag in FLAGS.items():
        value = v[field]
        if field == "pebble.sampler":
            value = FEED_TYPE[str(value)]
        out += [f"--{flag}", _flag_value(value)]
    out += ["--re-act", "tanh"]  # reedrl's base reward net: tanh output (B-Pref's default and scripts)
    for key, x in TEACHERS[str(v["pebble.teacher"])].items():
        out += [f"--{key.replace('_', '-')}", _flag_value(x)]
    out += ["--re-num-feed", "1"]  # stored by PPO_REWARD, read by nothing (B-Pref's default)
    return out


def set_flag(flags: list[str], flag: str, value: str) -> list[str]:
    """Replace (or append) ``--flag value`` in an argv list."""
    flags = list(flags)
    name = f"--{flag}"
    if name in flags:
        flags[flags.index(name) + 1] = value
    else:
        flags += [name, value]
    return flags


def flatten(config: dict, prefix: str = "") -> dict[str, object]:
    """reedrl's nested config.json -> {'ppo.batch_size': ..., ...}."""
    flat: dict[str, object] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value and key not in ("teacher_overrides", "env_kwargs"):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat
