# cpu-mini: a scaled-down version of the paper's walker-walk protocol that completes on a
# 2-core CPU in about four to five hours (resumable: re-running the sweep skips finished runs and
# resumes interrupted ones; --only pebble-rune runs one method). Every reduction from the paper is stated beside its value;
# everything not listed is the paper preset (src/reedrl/runs/presets.py).
#
#   reedrl sweep benchmarks/protocols/cpu-mini.yaml            # ~4-5 h on 2 cores: 2 runs at a time, 1 thread each
#   reedrl report runs/cpu-mini --out benchmarks/results/cpu-mini
name: cpu-mini
out: runs/cpu-mini
profile: paper
base:
  steps: 50000                  # paper 500k (T3); SB3-size SAC reaches ~450-500 ground truth by 40k
  eval_every: 5000              # B-Pref 10k: twice as many points on the shorter curve
  eval_episodes: 5              # B-Pref 10
  checkpoint_every: 5000
  sac.hidden_units: 256         # paper 1024 (T6): 2 x 1024 runs at ~6 updates/s on this CPU
  sac.batch_size: 256           # paper 512 (T3)
  pebble.num_unsup_steps: 4000  # paper 9000 (Sec. 5), scaled with the run length
  pebble.session_every: 4000    # paper K = 20k (T4): 10 sessions by step 41k instead of 189k
  reed.epochs: 5                # paper T5 walker: 20 epochs of SGD at batch 12 (~27 s per 100k-transition epoch here)
  reed.batch_size: 128          # paper T5 walker: 12
  reed.optimizer: adam          # paper T5 walker: SGD
  reed.lr: 0.0001               # paper T5 walker: 1e-3 (SGD); 1e-4 is T5's Adam rate (quadruped, button press)
methods:
  sac: {algo: sac}                                          # ground-truth reference
  pebble: {algo: pebble}
  reed-distillation: {algo: pebble, aux: reed-distillation}
  reed-contrastive: {algo: pebble, aux: reed-contrastive}
  pebble-rune: {algo: pebble, overrides: {bonus: rune}}    # the RUNE baseline (SPEC.md defaults: beta0 0.05, rho 1e-5)
  # Architecture control (issue 10): REED's SAF reward network without the auxiliary task, so
  # REED's effect is told apart from the architecture's. Added after the PEBBLE and REED rows
  # above had run: those predate the reset-update fix (one Polyak step per reset update), these
  # do not; cpu-mini-spr.yaml holds the same control with a PEBBLE rerun under the fix.
  pebble-saf: {algo: pebble, reward_net: saf}
  # SURF and MRN (issue 12) at their presets (BASELINES.md sections 1, 2), but for MRN's meta-step
  # interval, scaled with K: paper walker 1000 steps at K = 20k, here 200 at K = 4k (20 per session gap).
  # SURF's reward updates (ceil(1000 N / 128) iterations of 50 + 4 x 128 pairs of 60 steps) take
  # about an hour of a 2-core CPU per run.
  surf: {algo: pebble, overrides: {reward_trainer: surf}}
  mrn: {algo: pebble, overrides: {reward_trainer: mrn, mrn.num_meta_steps: 200}}
  reed-contrastive-surf-rune: {algo: pebble, aux: reed-contrastive, overrides: {reward_trainer: surf, bonus: rune}}
  # PrefPPO (issue 11) at the longest length that fits the issue's 120 min on 2 cores, not the
  # paper's 500k. Estimate: the whole PPO loop ran at 327 env steps/s with 2 threads on the idle
  # machine (benchmarks/results/ppo_loop.json, before the fused optimisers), so ~2 x 200 with two
  # 1-thread runs side by side; 15 runs x 500k = 7.5M steps would take ~5.2 h, and 120 min hold
  # ~2.9M steps: 192k per run (12 rollouts of 32 envs x 500 steps). K = 16k (paper T4 20k, which
  # whole rollouts make 32k: only 6 sessions would fit, 30 of the 50 queries) so that the 10
  # sessions of M = 5 fit (32k .. 176k). Paper T3 PPO column otherwise; REED with the base's
  # cpu-mini SPR settings. Measured since (2026-12-16, one thread per run, two runs side by side):
  # PPO ~14 min, PrefPPO ~22 min and PrefPPO + contrastive REED ~35 min per run, so the 15 runs
  # take ~2.9 h, not 120 min. 192k is kept: it is the shortest length whose sessions (at rollout
  # boundaries, 16k steps apart after the 32k of the unsupervised phase) spend the 50 queries.
  # prefppo.vector_env: sync is what the default (auto) resolves to for one-thread runs; it is
  # spelled out because these runs were started before auto became the default, and a sweep
  # resumes a run only under the config it started with.
  ppo: {algo: ppo, overrides: {steps: 192000, eval_every: 32000, prefppo.vector_env: sync}}
  prefppo: {algo: prefppo, overrides: {steps: 192000, eval_every: 32000, pebble.session_every: 16000,
                                       prefppo.vector_env: sync}}
  prefppo-contrastive: {algo: prefppo, aux: reed-contrastive,
                        overrides: {steps: 192000, eval_every: 32000, pebble.session_every: 16000,
                                    prefppo.vector_env: sync}}
grid:                           # seed first: runs go seed by seed, so a partial sweep has whole seeds
  - seed: [0, 1, 2, 3, 4]
    task: [walker-walk]
    method: [sac, pebble, reed-distillation, reed-contrastive, pebble-rune]
    feedback: [50]              # M = 5 per session (T4); 200 (M = 20) if the budget allows
    teacher: [oracle]
  - seed: [0, 1, 2, 3, 4]       # SURF, MRN and REED (contrastive) + SURF + RUNE (issue 12), PEBBLE + SAF (issue 10): in progress
    task: [walker-walk]
    method: [surf, mrn, reed-contrastive-surf-rune, pebble-saf]
    feedback: [50]
    teacher: [oracle]
  - seed: [0, 1, 2, 3, 4]       # PrefPPO (issue 11): all 15 runs in benchmarks/results/cpu-mini
    task: [walker-walk]
    method: [ppo, prefppo, prefppo-contrastive]
    feedback: [50]
    teacher: [oracle]
