"""Per-task defaults from the paper's tables, each value with its source.

Resolution order (later wins): dataclass defaults -> suite defaults -> task preset -> profile
-> CLI flags -> ``--set key=value`` overrides. The resolved config is saved with every run.

Sources: "Paper T3" = Table 3 (SAC/PPO train hyper-parameters), "Paper T4" = Table 4
(PEBBLE/PrefPPO), "Paper T5" = Table 5 (REED training), "Paper T6" = Table 6 (architectures),
"Paper T-ImgAug" = the appendix table "Image Augmentation hyper-parameters for the PEBBLE
reward + SSL model", "SPEC" = ../shared/SPEC.md (B-Pref values the paper leaves to its
references).

A task of a suite without its own rows (``gym/<id>``, a ``module:callable`` factory) takes the
rows of :data:`GENERIC_PRESET_SUITE` (DMC's: sizes, learning rates, budgets, M, K, segment
length), its episode length from the env's own time limit, plus ``GYM_TASK_PRESETS``.

With ``reward.obs=pixels`` the image-observation layers apply after the state ones:
``IMAGE_REED_PRESETS`` (Paper T5/T6 image rows) and, for ``aux=image-aug-*``,
``IMAGE_AUG_PRESET`` (Paper T-ImgAug).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

from reedrl.envs import canonical_task_name
from reedrl.errors import BudgetWarning, ConfigError, ProfileNote, UnknownNameError
from reedrl.runs.config import RunConfig, nested_update

# Feedback budget -> queries per session M (Paper T4). Keys are total queries.
QUERIES_PER_SESSION: dict[str, dict[int, int]] = {
    "dmc": {1000: 100, 500: 50, 200: 20, 100: 10, 50: 5},
    "metaworld": {20_000: 100, 10_000: 50, 5000: 25, 2500: 12},
    "toy": {100: 20, 50: 10},
}

SUITE_DEFAULTS: dict[str, dict[str, Any]] = {
    # The fields' defaults are the paper's DMC walker values (steps 500k, SAC 2 x 1024 with lr
    # 5e-4, reward_update 50, 500 queries, M = 50, K = 20k, l = 50; each cited on its field), so
    # the DMC row holds only what differs from them.
    "dmc": {
        "sac.batch_size": 512,  # Paper T3: 512 (DMC); B-Pref uses 1024 (SPEC): set sac.batch_size=1024
        "reward.batch_size": None,  # Paper Sec. 5: reward batch = M; B-Pref: 128 (reward.batch_size=128)
    },
    "metaworld": {
        "sac.hidden_units": 256,  # Paper T6: SAC 256 units (MetaWorld)
        "sac.hidden_layers": 3,  # Paper T6: SAC 3 hidden layers (MetaWorld)
        # sac.batch_size: the field's 1024, Paper T3's MetaWorld value (B-Pref uses 512, SPEC)
        "sac.actor_lr": 3e-4,  # Paper T3: 3e-4 (MetaWorld)
        "sac.critic_lr": 3e-4,  # Paper T3
        "reward.max_epochs": 10,  # SPEC: B-Pref reward_update 10 (MetaWorld)
        "reward.batch_size": None,  # Paper Sec. 5: reward batch = M; B-Pref: 128 (reward.batch_size=128)
        "pebble.feedback": 10_000,  # Paper Table 1 headline amount
        "pebble.session_every": 5000,  # Paper T4: K = 5k (MetaWorld)
        "pebble.segment_length": 25,  # Paper T4: l = 25 (MetaWorld); B-Pref scripts use 50 (SPEC)
    },
}

# The toy suite is ours (fast learning tests), so its values cite nothing but this purpose.
SUITE_DEFAULTS["toy"] = {
    "steps": 4000,
    "eval_every": 1000,
    "eval_episodes": 5,
    "checkpoint_every": 1000,
    "sac.hidden_units": 64,
    "sac.batch_size": 128,
    "sac.actor_lr": 1e-3,
    "sac.critic_lr": 1e-3,
    # B-Pref stops reward training at 0.97 train accuracy; on this toy that under-fits the
    # reward near the goal (measured: 2 of 3 seeds stall at about -30), so train all epochs.
    "reward.stop_accuracy": 1.0,
    "pebble.num_seed_steps": 500,
    "pebble.num_unsup_steps": 500,
    "pebble.feedback": 100,
    "pebble.queries_per_session": 20,
    "pebble.session_every": 500,
    "pebble.segment_length": 10,
    "pebble.reset_updates": 20,
}

GENERIC_PRESET_SUITE = "dmc"
"""The suite whose rows a task of any other suite (gym/, factories) takes: DMC's, the paper's
locomotion settings (Paper T3-T6 walker rows), the closest match to gymnasium's MuJoCo tasks."""

# Christiano et al. 2017 (Deep RL from Human Preferences, App. A) ran the MuJoCo locomotion tasks
# without their early termination, which encodes information about the task that a learner
# should get from preferences only; a falling Hopper's episodes (15 steps at random) would also
# be shorter than a query segment.
_NO_EARLY_TERMINATION = {"env_kwargs": {"terminate_when_unhealthy": False}}
GYM_TASK_PRESETS: dict[str, dict[str, Any]] = {
    f"gym/{name}-v{version}": _NO_EARLY_TERMINATION
    for name in ("Hopper", "Walker2d", "Ant", "Humanoid") for version in (4, 5)
}
"""gymnasium's MuJoCo locomotion tasks without early termination (HalfCheetah has none);
``--set env_kwargs.terminate_when_unhealthy=true`` restores gymnasium's own episodes."""

TASK_PRESETS: dict[str, dict[str, Any]] = {
    "dmc/walker-walk": {},  # Paper T3: lr 5e-4 walker, the fields' defaults
    "dmc/cheetah-run": {"sac.actor_lr": 1e-3, "sac.critic_lr": 1e-3},  # Paper T3: 1e-3 cheetah
    "dmc/quadruped-walk": {
        "sac.actor_lr": 1e-4,  # Paper T3: 1e-4 quadruped
        "sac.critic_lr": 1e-4,  # Paper T3
        "steps": 1_000_000,  # Paper T3: 1M quadruped
        "pebble.session_every": 30_000,  # Paper T4: K = 30k quadruped
    },
    "metaworld/button-press-v3": {},
    "metaworld/sweep-into-v3": {"steps": 1_000_000},  # Paper T3: 1M sweep into
    "metaworld/drawer-open-v3": {},
    "metaworld/drawer-close-v3": {},
    "metaworld/window-open-v3": {},
    "metaworld/door-open-v3": {},
}
"""The paper's nine tasks. Any other suite task runs with its suite's defaults."""

# SAF/SPR embedding sizes (Paper T6) and REED training rows for state observations (Paper T5).
# "T5 button press" stands in for the MetaWorld tasks T5 has no state row for.
REED_PRESETS: dict[str, dict[str, Any]] = {
    # Paper T5/T6 walker rows (state 20, action 10, comparison 5; SGD lr 1e-3, batch 12, 20
    # epochs, k = 1) are the fields' defaults; they stand in for DMC tasks without their own.
    "dmc": {},
    "metaworld": {  # Paper T6 MetaWorld sizes (comparison 5, the default); T5 button press row (k = 1)
        "reward.state_embed_size": 30, "reward.action_embed_size": 4,
        "reed.lr": 1e-4, "reed.epochs": 10, "reed.batch_size": 128, "reed.optimizer": "adam",
    },
    "toy": {"reward.state_embed_size": 8, "reward.action_embed_size": 4, "reed.comparison_units": 4,
            "reed.epochs": 5, "reed.batch_size": 128, "reed.optimizer": "adam"},
    "dmc/walker-walk": {},  # Paper T5/T6 walker: the defaults
    "dmc/cheetah-run": {"reward.state_embed_size": 17, "reward.action_embed_size": 6, "reed.comparison_units": 4},
    "dmc/quadruped-walk": {
        "reward.state_embed_size": 78, "reward.action_embed_size": 12, "reed.comparison_units": 10,
        "reed.lr": 1e-4, "reed.batch_size": 128, "reed.optimizer": "adam",  # 20 epochs: the default
    },
    "metaworld/sweep-into-v3": {
        "reed.lr": 5e-5, "reed.epochs": 5, "reed.batch_size": 256,  # Paper T5 sweep into
        "reed.every_n_updates": 5,  # Paper App. H: REED every 5th reward update for sweep-into
    },
}

# SURF and MRN, the paper's other baselines ("their own papers' hyper-parameters unchanged",
# [tex] L141; BASELINES.md sections 1 and 2, "[SURF]"/"[MRN]" = their public code). Applied to
# runs with reward_trainer=surf (the surf.* rows) or mrn (mrn.*) only; every other SURF value is SURFConfig's default
# (mu 4, tau 0.99, lambda_u 1, w 5, c 5, inv_label_ratio 10, labelled batch 128).
BASELINE_PRESETS: dict[str, dict[str, Any]] = {
    "dmc": {
        "surf.reward_update": 1000,  # [SURF] README walker run: reward_update 1000 (code default 200)
        # surf.inv_label_ratio stays SURFConfig's 10 (BASELINES.md section 1, "Defaults for reedrl": the
        # code default and the paper's notes' "10x"), although the same README walker command passes
        # inv_label_ratio=100: set surf.inv_label_ratio=100 for that command exactly (README, Deviations).
        "mrn.num_meta_steps": 1000,  # MRN paper (2°) and [MRN] README: 1000 walker (the DMC default here)
    },
    "metaworld": {
        "surf.reward_update": 20,  # [SURF] README hammer run: reward_update 20
        # mrn.num_meta_steps: MRNConfig's 5000, MRN (2°): hammer, button press, drawer open, window open
    },
    # ours (fast tests): measured on the toy task, not from a paper
    "toy": {"surf.reward_update": 30, "mrn.num_meta_steps": 500},
    "dmc/cheetah-run": {"surf.tau": 0.999, "mrn.num_meta_steps": 5000},  # SURF (2°): tau 0.999 cheetah; MRN (2°): 5000
    "dmc/quadruped-walk": {"mrn.num_meta_steps": 3000},  # MRN (2°): 3000 quadruped
    "metaworld/sweep-into-v3": {"surf.tau": 0.999, "mrn.num_meta_steps": 10_000},  # SURF (2°) 0.999; MRN (2°) 10000
    "metaworld/window-open-v3": {"surf.tau": 0.999},  # SURF (2°): tau 0.999 window open
    "metaworld/door-open-v3": {"mrn.num_meta_steps": 10_000},  # MRN (2°) and [MRN] README: 10000 door open
}

# Image-observation REED rows (Paper T5 "Image-space Observations"; Paper T6: comparison units
# 128 for images, embedding sizes as for states). Walker, cheetah and quadruped share one row.
_REED_IMAGE = {"reed.lr": 1e-4, "reed.epochs": 5, "reed.batch_size": 256, "reed.comparison_units": 128}
IMAGE_REED_PRESETS: dict[str, dict[str, Any]] = {
    # Paper T5 image: walker, cheetah, quadruped with Adam (their state rows use SGD), k = 1 (the default)
    "dmc": {**_REED_IMAGE, "reed.optimizer": "adam"},
    # Paper T5 image: button press, drawer open/close, window open, door open, Adam as their state
    # rows (k = 5: "a larger value of k was important for the MetaWorld experiments", App. "Train
    # Hyper-parameters").
    "metaworld": {**_REED_IMAGE, "reed.k": 5},
    "metaworld/sweep-into-v3": {"reed.batch_size": 512},  # Paper T5 image sweep into: batch 512, k 5
}
IMAGE_AUG_PRESET: dict[str, Any] = {
    "reward.lr": 1e-4,  # Paper T-ImgAug, reward model: learning rate 1e-4
    "reward.normalize_frames": True,  # Paper T-ImgAug: Normalize Images True (reward and SSL model)
    "reed.lr": 5e-5,  # Paper T-ImgAug, SSL model: learning rate 5e-5
    "reed.batch_size": 256,  # Paper T-ImgAug, SSL model: batch size 256
    # reed.augmentation: REEDConfig's "weak", Paper T-ImgAug: Use Strong Augmentations False
    # Epochs (5) and the Adam optimiser come from IMAGE_REED_PRESETS: "All hyper-parameters match
    # those specified in" the REED appendix except the table's (App. "Image Aug. Task Details").
    # Grayscale Images False: DMC frames are RGB already; MetaWorld frames stay grayscale (the
    # paper ran the ablation on DMC only).
}

# PPO and PrefPPO (``algo=ppo|prefppo``): Paper T3's PPO column ([tex] L768-780; BASELINES.md
# section 3). Steps are Paper T3's too (500k; 1M quadruped and sweep-into), as for SAC.
PPO_PRESETS: dict[str, dict[str, Any]] = {
    # PPOConfig's and PrefPPOConfig's defaults are Paper T3's DMC PPO column (lr 5e-5, batch 128,
    # rollout 500, gamma 0.99, clip 0.2, entropy 0, GAE 0.92, 32 envs walker), each on its field.
    "dmc": {
        "reward.lr": 5e-4,  # Paper [tex] L797: PrefPPO reward lr 5e-4 (DMC)
    },
    "metaworld": {
        "ppo.learning_rate": 3e-4,  # Paper T3 PPO: lr 3e-4 (MetaWorld); batch, gamma, clip, entropy, GAE as DMC
        "ppo.n_steps": 250,  # Paper T3 PPO: rollout 250 (MetaWorld)
        # Paper T3 lists sweep into with 8 and with 32 envs and no other MetaWorld task;
        # B-Pref's button-press run_ppo.sh uses 8 (BASELINES.md section 3).
        "prefppo.num_envs": 8,
        "reward.lr": 3e-4,  # Paper [tex] L797: PrefPPO reward lr 3e-4 (MetaWorld)
    },
    # ours (fast tests): a few thousand steps of a 2-D point
    "toy": {"steps": 20_000, "ppo.learning_rate": 1e-3, "ppo.batch_size": 64, "ppo.n_steps": 50, "ppo.n_epochs": 10,
            "ppo.unsuper_n_epochs": 10, "ppo.hidden_units": 64, "ppo.hidden_layers": 2, "prefppo.num_envs": 8,
            "prefppo.unsup_steps": 2000, "pebble.session_every": 2000},
    "dmc/cheetah-run": {"ppo.batch_size": 512, "prefppo.num_envs": 16},  # Paper T3 PPO: batch 512, 16 envs (cheetah)
    "dmc/quadruped-walk": {"prefppo.num_envs": 16},  # Paper T3 PPO: 16 envs (quadruped)
}
RUNE_PPO_PRESET: dict[str, Any] = {"rune.beta0": 0.01, "rune.decay": 0.0}
"""RUNE on PPO: a constant beta of 0.01 (BASELINES.md section 3: RUNE's train_PrefPPO_explore.py)."""

# Profile ``bpref``: B-Pref's own PrefPPO settings (its run_PrefPPO.sh scripts and argparse
# defaults, BASELINES.md section 3) for ``algo=ppo|prefppo``; SAC runs are unaffected.
_BPREF_LOOP = {
    # [BPref] on_policy_with_reward_algorithm.py: every episode is kept as a query candidate
    # (reward_model.add_data_batch never trims, where PEBBLE's add_data keeps max_size = 100);
    "pebble.recent_episodes": 0,
    # the teacher's margin is the mean return of SB3's ep_info_buffer, its last 100 episodes
    # (learn_reward: avg_train_true_return);
    "pebble.reference_episodes": 100,
    # learn_reward runs inside `if num_dones > 0`, K counted from the last session;
    "prefppo.sessions_at_episode_ends": True,
    # r_hat_batch and add_data_batch get the VecNormalize-d self._last_obs;
    "prefppo.reward_normalized_obs": True,
    # B-Pref's SB3 (0.x) bootstraps nothing at a time limit: its dones are terminal.
    "ppo.truncation_as_terminal": True,
    # reward training: re_update epochs with its 0.97 early stop (learn_reward) is
    # RewardModelConfig's stop_accuracy; --re-batch 128 is train_PrefPPO.py's default.
}
BPREF_PPO_PRESETS: dict[str, dict[str, Any]] = {
    # As PPO_PRESETS where B-Pref agrees (lr 5e-5 DMC / 3e-4 MetaWorld, GAE 0.92, MetaWorld batch
    # 128); gSDE's sample frequency 4 is PPOConfig's default.
    "dmc": {"steps": 4_000_000, "ppo.clip_range": 0.4, "ppo.clip_decay": True,
            "ppo.batch_size": 64, "ppo.use_sde": True,
            "prefppo.num_envs": 32, "reward.lr": 3e-4, "reward.batch_size": 128,
            "reward.max_epochs": 100,  # train_PrefPPO.py --re-update 100 (its DMC scripts keep it)
            **_BPREF_LOOP},
    "metaworld": {"steps": 3_000_000, "ppo.clip_range": 0.4, "ppo.clip_decay": True, "ppo.use_sde": True,
                  "prefppo.num_envs": 16, "reward.batch_size": 128,
                  "reward.max_epochs": 50,  # the MetaWorld run_PrefPPO.sh scripts: --re-update 50
                  **_BPREF_LOOP},
    "toy": {},
    "dmc/quadruped-walk": {"ppo.batch_size": 128, "ppo.gae_lambda": 0.9, "prefppo.num_envs": 16},
    "metaworld/sweep-into-v3": {"ppo.batch_size": 256, "prefppo.num_envs": 32},
}

BPREF_PPO_BASELINE_PRESETS: dict[str, dict[str, Any]] = {
    # ``--profile bpref --algo ppo``: B-Pref's PPO baseline scripts where they differ from its
    # PrefPPO ones (walker's run_ppo.sh is BPREF_PPO_PRESETS["dmc"]).
    "metaworld/button-press-v3": {"steps": 4_000_000, "prefppo.num_envs": 8},  # scripts/button_press/run_ppo.sh
    "metaworld/sweep-into-v3": {"steps": 4_000_000, "ppo.learning_rate": 3e-5},  # scripts/sweep_into/run_ppo.sh
}

# Profile ``mlreed``: the REED authors' public code's own values (apple/ml-reed aa72b74; paths
# below are in that repository) where they differ from what the paper profile resolves, for
# runs with --aux reed-* on state observations. ml-reed's launcher
# (reed/experiments/run_preference_experiment.py run_experiment) composes reed/experiment_configs/train_REED.yaml
# (+ agent/sac.yaml) with the task file's `pebble` section and its `contrastive_reed` or
# `distillation_reed` section (the objective of --aux); reward_train_batch =
# preference_dataset_update_size = max_feedback / 10 (DMC) or / 200 (MetaWorld) is the paper's M
# and reedrl's reward.batch_size=null. Only REED and reward-model values are set here; the rest
# stays the paper profile's. The applied rows are MLREED_REED_PRESETS[objective][task].
#
# Not set: values the paper profile keeps because they are not REED or reward-model values --
#   SAC batch: ml-reed reed/experiment_configs/agent/sac.yaml agent.params.batch_size 1024 (DMC), reed/experiment_configs/tasks/<metaworld task>.yaml
#     pebble.agent.params.batch_size 512 (reedrl: Paper T3, 512 DMC / 1024 MetaWorld);
#   segment length: ml-reed reed/experiment_configs/train_REED.yaml segment_size 50 on MetaWorld too (reedrl: Paper T4, 25);
#   steps: ml-reed reed/experiment_configs/tasks/drawer_open.yaml pebble.num_train_steps 1000000 (reedrl: Paper T3, 500k);
#   the launcher's MetaWorld action_repeat=5 (read by BPref/train_PEBBLE.py only, not by REED's
#     loop) and its env names (MetaWorld v2; reedrl v3).
# Not mapped (ml-reed keys with no reedrl field):
#   with_batch_norm (MetaWorld sections: true; only the k-step state network reads it, i.e.
#     sweep-into's contrastive REED: BatchNorm after the trunk, g_d and h_pro);
#   the distillation prediction head's shape: ml-reed reed/models/self_predictive_representations_model.py
#     StateActionSelfPredictiveRepresentationsNetwork: Linear(c, c/8 if c > 16 else c, no bias),
#     BatchNorm1d, ReLU, Linear(., c) (reedrl: one Linear(c, c));
#   the k-step network: ml-reed rolls the latent forward k steps with each action and compares every
#     step (StateActionKStepSelfPredictiveRepresentationsNetwork); reedrl's reed.k pairs (s_t, a_t)
#     with s_{t+k};
#   the reward early stop, hard-coded: ml-reed reed/models/reward_model.py `np.mean(ensemble_accuracies[epoch])
#     >= 0.97` (reedrl reward.stop_accuracy 0.97 with `>`: unequal only at exactly 0.97);
#   keys read by nothing in REED's loop: normalize_states (MetaWorld distillation: true),
#     gaussian_noise_states_prob, feature_dropout, joint_learning, self_future_consistency_pretrain;
#     self_future_consistency_projection_size / _architecture / _num_hidden_layers (image networks
#     only); temperature 0. of the distillation sections (no temperature in that loss).
_MLREED_COMPARISON = {
    # ml-reed reed/experiment_configs/train_REED.yaml self_future_consistency_comparison_hidden_size (no task file sets it):
    # the k = 1 state network's consistency_comparison_dim (reed/algorithms/reed.py construct_sfc_ensemble)
    "reed.comparison_units": 256,
}
_MLREED_METAWORLD_CONTRASTIVE = {
    **_MLREED_COMPARISON,
    "reed.temperature": 0.1,  # ml-reed reed/experiment_configs/tasks/<task>.yaml contrastive_reed.temperature
    "reward.state_embed_size": 10,  # ml-reed reed/experiment_configs/tasks/<task>.yaml contrastive_reed.reward_state_embed_dim
    "reed.every_n_updates": 4,  # ml-reed reed/experiment_configs/tasks/<task>.yaml contrastive_reed.sfc_train_interval
}
_MLREED_METAWORLD_DISTILLATION = {
    **_MLREED_COMPARISON,
    "reed.lr": 5e-5,  # ml-reed reed/experiment_configs/tasks/<task>.yaml distillation_reed.self_future_consistency_lr
    "reed.epochs": 20,  # ml-reed reed/experiment_configs/tasks/<task>.yaml distillation_reed.self_future_consistency_epochs
    "reed.batch_size": 256,  # ml-reed reed/experiment_configs/tasks/<task>.yaml distillation_reed.self_future_consistency_batch
    "reward.state_embed_size": 39,  # ml-reed reed/experiment_configs/tasks/<task>.yaml distillation_reed.reward_state_embed_dim
    "reed.every_n_updates": 4,  # ml-reed reed/experiment_configs/tasks/<task>.yaml distillation_reed.sfc_train_interval
}
MLREED_TASK_FILES: dict[str, str] = {
    "dmc/walker-walk": "walker_walk", "dmc/cheetah-run": "cheetah_run", "dmc/quadruped-walk": "quadruped_walk",
    "metaworld/button-press-v3": "button_press", "metaworld/sweep-into-v3": "sweep_into",
    "metaworld/drawer-open-v3": "drawer_open", "metaworld/drawer-close-v3": "drawer_close",
    "metaworld/window-open-v3": "window_open", "metaworld/door-open-v3": "door_open",
}
"""reedrl task -> ml-reed's task config, reed/experiment_configs/tasks/<name>.yaml (the
launcher's TASK_TO_CONFIG): the tasks ``--profile mlreed`` has values for."""
_METAWORLD_MLREED = [task for task in MLREED_TASK_FILES if task.startswith("metaworld/") and task != "metaworld/sweep-into-v3"]
MLREED_REED_PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "contrastive": {  # --aux reed-contrastive: the task files' contrastive_reed sections
        "dmc/walker-walk": {
            **_MLREED_COMPARISON,
            "reed.temperature": 0.5,  # ml-reed reed/experiment_configs/tasks/walker_walk.yaml contrastive_reed.temperature
        },
        "dmc/cheetah-run": {
            **_MLREED_COMPARISON,
            "reed.temperature": 0.5,  # ml-reed reed/experiment_configs/tasks/cheetah_run.yaml contrastive_reed.temperature
        },
        "dmc/quadruped-walk": {
            **_MLREED_COMPARISON,
            "reed.temperature": 0.5,  # ml-reed reed/experiment_configs/tasks/quadruped_walk.yaml contrastive_reed.temperature
        },
        # button_press, drawer_open, drawer_close, window_open, door_open.yaml: one contrastive_reed section
        **{task: _MLREED_METAWORLD_CONTRASTIVE for task in _METAWORLD_MLREED},
        "metaworld/sweep-into-v3": {
            "reed.temperature": 0.1,  # ml-reed reed/experiment_configs/tasks/sweep_into.yaml contrastive_reed.temperature
            "reward.state_embed_size": 10,  # ml-reed reed/experiment_configs/tasks/sweep_into.yaml contrastive_reed.reward_state_embed_dim
            "reed.every_n_updates": 4,  # ml-reed reed/experiment_configs/tasks/sweep_into.yaml contrastive_reed.sfc_train_interval (Paper App. H: 5)
            "reed.k": 10,  # ml-reed reed/experiment_configs/tasks/sweep_into.yaml contrastive_reed.k_step_future_predictions (Paper T5: 1)
            # k > 1 builds the k-step state network, which reads consistency_comparison_dim (reed/algorithms/reed.py
            # construct_sfc_ensemble), a key train_REED.yaml lacks: as released the run stops there. 32 is
            # that network's constructor default (reed/models/self_predictive_representations_model.py
            # StateActionKStepSelfPredictiveRepresentationsNetwork), as ../shared/bench/mlreed-learning fills
            # the other missing keys.
            "reed.comparison_units": 32,
        },
    },
    "distillation": {  # --aux reed-distillation: the task files' distillation_reed sections
        # walker_walk, cheetah_run, quadruped_walk.yaml distillation_reed: the paper's T5/T6 rows but the width
        "dmc/walker-walk": _MLREED_COMPARISON,
        "dmc/cheetah-run": _MLREED_COMPARISON,
        "dmc/quadruped-walk": _MLREED_COMPARISON,
        # button_press, drawer_open, drawer_close, window_open, door_open.yaml: one distillation_reed section
        **{task: _MLREED_METAWORLD_DISTILLATION for task in _METAWORLD_MLREED},
        "metaworld/sweep-into-v3": {
            **_MLREED_COMPARISON,
            "reed.lr": 1e-4,  # ml-reed reed/experiment_configs/tasks/sweep_into.yaml distillation_reed.self_future_consistency_lr
            "reed.epochs": 20,  # ml-reed reed/experiment_configs/tasks/sweep_into.yaml distillation_reed.self_future_consistency_epochs
            "reed.batch_size": 128,  # ml-reed reed/experiment_configs/tasks/sweep_into.yaml distillation_reed.self_future_consistency_batch
            "reward.state_embed_size": 78,  # ml-reed reed/experiment_configs/tasks/sweep_into.yaml distillation_reed.reward_state_embed_dim
            "reward.action_embed_size": 12,  # ml-reed reed/experiment_configs/tasks/sweep_into.yaml distillation_reed.reward_action_embed_dim
            # ml-reed reed/experiment_configs/tasks/sweep_into.yaml distillation_reed sets no sfc_train_interval: train_REED.yaml's 1
            # (reedrl's paper profile: Paper App. H, every 5th)
            "reed.every_n_updates": 1,
        },
    },
}

PROFILES: dict[str, dict[str, Any]] = {
    "paper": {},
    "bpref": {},  # B-Pref's PrefPPO settings: BPREF_PPO_PRESETS (PPO runs only)
    # A few-minute CPU demo, not a result: small networks (SAC 2 x 256, batch 256), 20k steps,
    # 5 feedback sessions of 20 queries.
    "demo": {
        "steps": 20_000,
        "eval_every": 10_000,
        "eval_episodes": 2,
        "checkpoint_every": 5000,
        "sac.hidden_units": 256,
        "sac.hidden_layers": 2,
        "sac.batch_size": 256,
        "pebble.num_seed_steps": 1000,
        "pebble.num_unsup_steps": 4000,
        "pebble.feedback": 100,
        "pebble.queries_per_session": 20,
        "pebble.session_every": 3000,
        "pebble.segment_length": 50,
        "reward.max_epochs": 50,
        # used with --aux reed-*: fewer, larger SPR batches than Paper T5 (SGD, batch 12, 20 epochs)
        "reed.epochs": 5,
        "reed.batch_size": 128,
        "reed.optimizer": "adam",
        "reed.lr": 1e-4,
    },
    # The REED authors' code's values (apple/ml-reed) for --aux reed-* on state observations:
    # MLREED_REED_PRESETS, per objective and task (runs without REED are the paper profile's).
    "mlreed": {},
}
"""Named bundles of overrides: ``paper`` (default, the paper's settings), ``bpref`` (B-Pref's
PrefPPO settings), ``demo`` and ``mlreed`` (ml-reed's own REED values)."""

DEMO_PPO_PROFILE: dict[str, Any] = {
    # --profile demo with --algo ppo/prefppo, after the PPO presets: the paper's 32 envs x 500
    # steps make one 16k rollout, and PrefPPO asks at rollout boundaries, so the demo's 20k steps
    # would hold no session. 6 envs (the first step's k-NN entropy needs k + 1 = 6 states) x 250
    # steps make 1.5k rollouts; the first session needs a complete episode in every env (6k for
    # DMC's 1000 steps), and K = 3k puts the demo's 5 sessions at 6k, 9k, ..., 18k.
    "prefppo.num_envs": 6,
    "ppo.n_steps": 250,
    "prefppo.unsup_steps": 6000,
}


def preset_suite(task: str) -> str:
    """The suite whose rows ``task`` (canonical) takes: its own, else GENERIC_PRESET_SUITE."""
    suite = task.split("/", 1)[0]
    return suite if suite in SUITE_DEFAULTS else GENERIC_PRESET_SUITE


def preset_layers(
    name: str, algo: str = "pebble", profile: str = "paper", aux: str = "none", pixels: bool = False,
    reward_trainer: str = "bt",
) -> list[tuple[str, dict[str, Any]]]:
    """The preset rows that apply to canonical task ``name``, in resolution order (a later row
    wins), each as ``("TABLE[row]", values)``. The SURF and MRN rows of ``BASELINE_PRESETS``
    apply to runs with that reward trainer only: a run that does not read them keeps the
    fields' defaults, so the resolved config of every run made before SURF and MRN existed is
    unchanged (a sweep resumes or skips it)."""
    suite = preset_suite(name)

    def baseline(row: str) -> dict[str, Any]:
        return {k: v for k, v in BASELINE_PRESETS.get(row, {}).items() if k.split(".", 1)[0] == reward_trainer}

    rows: list[tuple[str, dict[str, Any]]] = [
        (f"SUITE_DEFAULTS[{suite}]", SUITE_DEFAULTS[suite]),
        (f"TASK_PRESETS[{name}]", TASK_PRESETS.get(name, {})),
        (f"GYM_TASK_PRESETS[{name}]", GYM_TASK_PRESETS.get(name, {})),
        (f"REED_PRESETS[{suite}]", REED_PRESETS[suite]),
        (f"REED_PRESETS[{name}]", REED_PRESETS.get(name, {})),
        (f"BASELINE_PRESETS[{suite}]", baseline(suite)),
        (f"BASELINE_PRESETS[{name}]", baseline(name)),
    ]
    if pixels:
        rows += [(f"IMAGE_REED_PRESETS[{suite}]", IMAGE_REED_PRESETS.get(suite, {})),
                 (f"IMAGE_REED_PRESETS[{name}]", IMAGE_REED_PRESETS.get(name, {}))]
        if aux.startswith("image-aug-"):
            rows.append(("IMAGE_AUG_PRESET", IMAGE_AUG_PRESET))
    rows.append((f"PROFILES[{profile}]", PROFILES[profile]))
    if profile == "mlreed" and aux.startswith("reed-") and not pixels:
        objective = aux.removeprefix("reed-")
        rows.append((f"MLREED_REED_PRESETS[{objective}][{name}]", MLREED_REED_PRESETS[objective].get(name, {})))
    if algo in ("ppo", "prefppo"):
        rows += [(f"PPO_PRESETS[{suite}]", PPO_PRESETS[suite]), (f"PPO_PRESETS[{name}]", PPO_PRESETS.get(name, {}))]
        if profile == "bpref":
            rows += [(f"BPREF_PPO_PRESETS[{suite}]", BPREF_PPO_PRESETS[suite]),
                     (f"BPREF_PPO_PRESETS[{name}]", BPREF_PPO_PRESETS.get(name, {}))]
            if algo == "ppo":
                rows.append((f"BPREF_PPO_BASELINE_PRESETS[{name}]", BPREF_PPO_BASELINE_PRESETS.get(name, {})))
        if profile == "demo":
            rows.append(("DEMO_PPO_PROFILE", DEMO_PPO_PROFILE))
        if algo == "prefppo":
            rows.append(("RUNE_PPO_PRESET", RUNE_PPO_PRESET))
    return [(label, row) for label, row in rows if row]


def resolve_config(
    task: str,
    algo: str = "pebble",
    profile: str = "paper",
    overrides: dict[str, Any] | None = None,
    aux: str = "none",
    reward_obs: str | None = None,
) -> RunConfig:
    """Build the run config for ``task`` from the presets, a profile and dotted overrides.

    Setting ``pebble.feedback`` without ``pebble.queries_per_session`` picks M from the paper's
    table for that amount, and fails naming both fields when the amount is not in the table.
    ``reward_obs`` (``state``/``pixels``; None: ``overrides["reward.obs"]`` or ``state``)
    selects the image-observation presets; pixels imply the SAF reward network.
    """
    name = canonical_task_name(task)
    suite = preset_suite(name)
    if profile not in PROFILES:
        raise UnknownNameError("profile", profile, PROFILES)
    user = dict(overrides or {})
    if reward_obs is not None:
        user["reward.obs"] = reward_obs
    pixels = user.get("reward.obs", "state") == "pixels"
    if profile == "mlreed":
        _check_mlreed(name, aux, pixels)
    layers: dict[str, Any] = {}
    for _, row in preset_layers(name, algo, profile, aux, pixels, user.get("reward_trainer", "bt")):
        layers.update(row)
    if aux != "none" or pixels:
        # REED and the image-aug ablation share the SAF network's encoders (paper Sec. 4, App.
        # "Image Aug. Task Details"); frames need its separate (conv) state encoder.
        layers["reward.network"] = "saf"
    explicit = set(user)  # before M is filled in from the paper's table
    derive_m = "pebble.feedback" in user and "pebble.queries_per_session" not in user
    if derive_m and profile != "demo":
        user["pebble.queries_per_session"] = _queries_for(suite, user["pebble.feedback"])
    base = RunConfig(task=name, algo="sac").to_dict()
    merged = nested_update(base, {**layers, **user, "algo": algo, "task": name, "aux": aux})
    config = RunConfig.from_dict(merged)
    if suite != name.split("/", 1)[0] and config.episode_length is None:
        # An env of our own: its time limit becomes part of the config (shown, and kept if
        # the env's registration changes), as the generic preset documents.
        from reedrl.envs import make_env

        env = make_env(name, seed=0, env_kwargs=config.env_kwargs)
        config = dataclasses.replace(config, episode_length=int(env.episode_length))
        env.close()
    if derive_m and profile == "demo" and algo in ("pebble", "prefppo"):
        config = _demo_queries_per_session(config)
    if algo in ("pebble", "prefppo"):
        config = _spendable_budget(config, suite, explicit)
    return config


def _check_mlreed(name: str, aux: str, pixels: bool) -> None:
    """``--profile mlreed`` holds ml-reed's REED values for its nine task configs on state
    observations; a REED run it has no values for is refused rather than run on a mix."""
    if pixels:
        raise ConfigError(
            "--profile mlreed holds ml-reed's values for state observations only (its image runs, "
            "train_REED_images.yaml, train_PEBBLE_images.yaml and train_PEBBLE_image_augmentations.yaml, are not mapped); use --profile paper with "
            "reward.obs=pixels"
        )
    if aux.startswith("reed-") and name not in MLREED_TASK_FILES:
        tasks = ", ".join(f"{task} ({file})" for task, file in MLREED_TASK_FILES.items())
        raise ConfigError(
            f"--profile mlreed: ml-reed has no task config for {name} (reed/experiment_configs/tasks/ holds "
            f"{tasks}); use --profile paper"
        )


_SCHEDULE_FIELDS = ("steps", "pebble.session_every", "pebble.num_seed_steps", "pebble.num_unsup_steps",
                    "pebble.queries_per_session")


_PPO_SCHEDULE_FIELDS = ("steps", "pebble.session_every", "prefppo.unsup_steps", "prefppo.num_envs", "ppo.n_steps",
                        "pebble.queries_per_session")


def feedback_schedule(config: RunConfig) -> tuple[int, int]:
    """(step of the first session, steps between sessions) of a preference run. PEBBLE: the
    end of its unsupervised phase, then K. PrefPPO asks at rollout boundaries (every
    ``num_envs * n_steps`` steps): the first one at or after ``prefppo.unsup_steps``, then every
    K rounded up to whole rollouts (B-Pref: walker's 32 envs make K = 20k an effective 32k)."""
    pebble = config.pebble
    if config.algo != "prefppo":
        return pebble.first_session_step, pebble.session_every
    rollout = config.prefppo.num_envs * config.ppo.n_steps
    return max(1, -(-config.prefppo.unsup_steps // rollout)) * rollout, -(-pebble.session_every // rollout) * rollout


def _sessions(config: RunConfig) -> int:
    """Feedback sessions the schedule fits in ``steps``."""
    first, every = feedback_schedule(config)
    return 0 if first >= config.steps else (config.steps - 1 - first) // every + 1


def spendable_feedback(config: RunConfig) -> int:
    """Queries a run of ``config`` asks at most: M at each session its loop holds below
    ``steps`` (:func:`feedback_schedule`), until ``pebble.feedback`` is spent."""
    return min(config.pebble.feedback, _sessions(config) * config.pebble.queries_per_session)


def _demo_queries_per_session(config: RunConfig) -> RunConfig:
    """``--profile demo --feedback N``: the demo's schedule is not the paper's, so M is what
    spends N over its sessions (a note says so), not the paper's table entry for N."""
    sessions = _sessions(config)
    if sessions == 0:
        return config  # _spendable_budget names the fixes
    feedback = config.pebble.feedback
    queries = -(-feedback // sessions)
    warnings.warn(ProfileNote(
        f"--profile demo: pebble.queries_per_session (M) = {queries} so that its {sessions} sessions spend "
        f"pebble.feedback={feedback} (set pebble.queries_per_session to choose M)"
    ), stacklevel=3)
    return dataclasses.replace(config, pebble=dataclasses.replace(config.pebble, queries_per_session=queries))


def _spendable_budget(config: RunConfig, suite: str, user: set[str]) -> RunConfig:
    """A budget the schedule cannot spend: an error naming the fields, or -- where the paper's
    own tables disagree (a paper amount with the presets' schedule: MetaWorld's 500k steps, K =
    5k and first session at 10k fit 98 sessions) -- a :class:`BudgetWarning` and the config
    resolved to the spendable budget, with the asked one in ``pebble.feedback_requested``."""
    pebble = config.pebble
    first, every = feedback_schedule(config)
    sessions = _sessions(config)
    spendable = spendable_feedback(config)
    if spendable >= pebble.feedback:
        return config
    fits = f"{config.steps} steps with the first session at {first} and one every {every} " \
           f"fit {sessions} sessions of M = {pebble.queries_per_session}: {spendable} queries"
    fields = _SCHEDULE_FIELDS if config.algo == "pebble" else _PPO_SCHEDULE_FIELDS
    explicit = [key for key in fields if key in user]
    if explicit or pebble.feedback not in QUERIES_PER_SESSION.get(suite, {}) or spendable == 0:
        first_fields = ("pebble.num_seed_steps, pebble.num_unsup_steps" if config.algo == "pebble"
                        else "prefppo.unsup_steps, prefppo.num_envs, ppo.n_steps")
        raise ConfigError(
            f"pebble.feedback={pebble.feedback} cannot be spent: {fits}; fixes: lower pebble.feedback, raise "
            f"pebble.queries_per_session (M) or steps, or lower pebble.session_every (K) or {first_fields} "
            f"(the first session's step)"
        )
    warnings.warn(BudgetWarning(
        f"{config.task}: the paper's budget of {pebble.feedback} queries cannot be spent ({fits}; the paper's Tables 3 "
        f"and 4 disagree here): this run uses pebble.feedback={spendable} (pebble.feedback_requested={pebble.feedback})"
    ), stacklevel=3)
    return dataclasses.replace(
        config, pebble=dataclasses.replace(pebble, feedback=spendable, feedback_requested=pebble.feedback)
    )


def _queries_for(suite: str, feedback: Any) -> int:
    table = QUERIES_PER_SESSION[suite]
    if feedback in table:
        return table[feedback]
    amounts = ", ".join(str(k) for k in sorted(table))
    raise ConfigError(
        f"pebble.feedback={feedback} is not one of the paper's {suite} amounts ({amounts}); "
        "set pebble.queries_per_session (M) explicitly"
    )
