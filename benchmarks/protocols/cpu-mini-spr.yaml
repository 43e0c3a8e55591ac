# cpu-mini-spr: does REED help at CPU scale when its SPR task trains as the paper trains it?
# cpu-mini (cpu-mini.yaml) gave REED 5 Adam epochs of batch 128 per session, about 40x fewer SPR
# updates than the paper's walker settings (Paper T5: SGD lr 1e-3, batch 12, 20 epochs); its
# README analysis names that as the likely reason REED did not separate from PEBBLE. Here both
# REED variants train with Paper T5's walker row (the preset: nothing overridden), and PEBBLE +
# SAF network (reward.network=saf, no auxiliary task) separates REED's effect from the SAF
# architecture's. Everything else is cpu-mini's scaled-down protocol, value for value.
#
# PEBBLE is rerun for seeds 0-9 here (not only 5-9 added to cpu-mini's 0-4): cpu-mini's PEBBLE
# runs predate the reset-update fix (one Polyak step per reset update), which changes PEBBLE
# itself, so mixing them would compare two PEBBLEs. SAC (algo=sac) is untouched by every fix
# since cpu-mini, so its 5 cpu-mini seeds are the reference (scripts/report-cpu-mini.sh
# cpu-mini-spr copies them in; their configs match).
#
#   bash scripts/run-cpu-mini.sh cpu-mini-spr    # resumable; see COMMAND.md for the compute
#   bash scripts/report-cpu-mini.sh cpu-mini-spr
name: cpu-mini-spr
out: runs/cpu-mini-spr
profile: paper
base:
  steps: 50000                  # paper 500k (T3); as cpu-mini
  eval_every: 5000              # B-Pref 10k; as cpu-mini
  eval_episodes: 5              # B-Pref 10; as cpu-mini
  checkpoint_every: 5000
  sac.hidden_units: 256         # paper 1024 (T6); as cpu-mini
  sac.batch_size: 256           # paper 512 (T3); as cpu-mini
  pebble.num_unsup_steps: 4000  # paper 9000 (Sec. 5); as cpu-mini
  pebble.session_every: 4000    # paper K = 20k (T4); as cpu-mini
  # reed.*: not overridden: Paper T5 walker (SGD lr 1e-3, batch 12, 20 epochs, k = 1)
methods:
  pebble: {algo: pebble}
  pebble-saf: {algo: pebble, reward_net: saf}              # architecture control: SAF network, no SPR
  reed-contrastive: {algo: pebble, aux: reed-contrastive}
  reed-distillation: {algo: pebble, aux: reed-distillation}
grid:                           # seed first: runs go seed by seed, so a partial sweep has whole seeds
  - seed: [0, 1, 2, 3, 4]
    task: [walker-walk]
    method: [pebble, pebble-saf, reed-contrastive, reed-distillation]
    feedback: [50]              # M = 5 per session (T4)
    teacher: [oracle]
  - seed: [5, 6, 7, 8, 9]
    task: [walker-walk]
    method: [pebble, pebble-saf, reed-contrastive]
    feedback: [50]
    teacher: [oracle]
