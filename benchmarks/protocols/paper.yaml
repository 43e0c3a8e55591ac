# The paper's protocol at full scale (for GPUs and clusters): Table 1's grid (state
# observations, oracle labeller, disagreement sampling, 10 seeds) and the labeller comparison
# (Fig. 4: quadruped-walk, oracle/mistake/noisy/equal, 50/500/1000 queries). Every setting is
# the paper preset (src/reedrl/runs/presets.py cites each value). The paper's own
# numbers for Table 1 are in paper-table1.csv beside this file.
#
#   reedrl sweep benchmarks/protocols/paper.yaml --backend ray --address auto
#   reedrl report runs/paper
#
# RUNE, SURF and MRN are Table 1's baseline columns: RUNE with SPEC.md's defaults, SURF and MRN
# with their own code's published settings (BASELINES.md sections 1 and 2; the presets cite each:
# SURF mu 4, tau 0.99 / 0.999 cheetah and sweep-into, reward_update 1000 DMC / 20 MetaWorld; MRN
# num_meta_steps 1000 walker, 3000 quadruped, 5000 cheetah and button-press, 10000 sweep-into).
name: paper
out: runs/paper
profile: paper
methods:
  sac: {algo: sac}                                          # ground-truth reference (normalisation)
  pebble: {algo: pebble}
  reed-distillation: {algo: pebble, aux: reed-distillation}
  reed-contrastive: {algo: pebble, aux: reed-contrastive}
  rune: {algo: pebble, overrides: {bonus: rune}}            # Table 1 baseline (PEBBLE + RUNE)
  surf: {algo: pebble, overrides: {reward_trainer: surf}}   # Table 1 baseline (SURF)
  mrn: {algo: pebble, overrides: {reward_trainer: mrn}}     # Table 1 baseline (MRN)
  ppo: {algo: ppo}                                          # ground-truth reference of the PrefPPO rows
  prefppo: {algo: prefppo}
  prefppo-distillation: {algo: prefppo, aux: reed-distillation}
  prefppo-contrastive: {algo: prefppo, aux: reed-contrastive}
grid:
  - task: [walker-walk, quadruped-walk, cheetah-run]        # Table 1, DMC rows
    method: [sac, pebble, reed-distillation, reed-contrastive, rune, surf, mrn]
    feedback: [500, 50]
    teacher: [oracle]
    seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  # Table 1, MetaWorld rows. The paper's amounts 10k and 2.5k cannot be spent on its own schedule
  # (T3: 500k steps, 1M sweep-into; T4: K = 5k, M = 50 and 12; first session at 10k): what these
  # runs really hold is button-press 4,900 and 1,176 queries (98 sessions), sweep-into 9,900 and
  # 2,376 (198 sessions). Each run resolves its budget to that with a warning
  # (pebble.feedback_requested keeps the paper's), and reports group and label it by the
  # feedback it used.
  - task: [button-press, sweep-into]
    method: [sac, pebble, reed-distillation, reed-contrastive, rune, surf, mrn]
    feedback: [10000, 2500]                                 # spent: 4900/1176 (button-press), 9900/2376 (sweep-into)
    teacher: [oracle]
    seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  - task: [quadruped-walk]                                  # Fig. 4, labeller comparison
    method: [sac, pebble, reed-distillation, reed-contrastive]
    feedback: [1000, 500, 50]
    teacher: [oracle, mistake, noisy, equal]
    seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  # The PrefPPO rows of the appendix tables of normalised returns (state observations): every
  # labeller, normalised by PPO on the ground truth. MetaWorld has no distillation row (the
  # paper: its state encoders collapse). PrefPPO's Paper T3 column, BASELINES.md section 3.
  - task: [walker-walk, cheetah-run, quadruped-walk]
    method: [ppo, prefppo, prefppo-distillation, prefppo-contrastive]
    feedback: [1000, 500, 200, 100, 50]
    teacher: [oracle, mistake, equal, skip, myopic, noisy]
    seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  - task: [button-press, sweep-into]
    method: [ppo, prefppo, prefppo-contrastive]
    # PrefPPO's sessions fall on rollout boundaries (first at 32k, then every 6k in place of
    # K = 5k), so these budgets cannot be spent either: the runs hold button-press 7,800, 3,900,
    # 1,950 and 936 queries, sweep-into 16,200, 8,100, 4,050 and 1,944 (resolved with a warning,
    # pebble.feedback_requested keeping the paper's; reports group them by the feedback used).
    feedback: [20000, 10000, 5000, 2500]
    teacher: [oracle, mistake, equal, skip, myopic, noisy]
    seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
