# cpu-100k (issue 29): does contrastive REED's late lead in cpu-mini-spr become a measurable gain
# when the policy trains on after feedback ends? cpu-mini-spr exactly (the same 10 sessions of
# M = 5 at 5k, 9k, ..., 41k; the same SAC, REED (Paper T5 walker row) and reward settings), trained
# to 100k steps instead of 50k, so feedback ends at 41% of training (paper walker: 10 sessions by
# ~189k of 500k, 38%; cpu-mini-spr: 82%). SAC on the ground truth (5 seeds) is the normalisation
# reference, rerun at 100k (cpu-mini's SAC runs stop at 50k).
#
#   bash scripts/run-cpu-mini.sh cpu-100k      # resumable; ~16 h of run time (issue 29's estimate)
#   bash scripts/report-cpu-mini.sh cpu-100k
name: cpu-100k
out: runs/cpu-100k
profile: paper
base:
  steps: 100000                 # paper 500k (T3); cpu-mini-spr 50k
  eval_every: 5000              # B-Pref 10k; as cpu-mini-spr
  eval_episodes: 5              # B-Pref 10; as cpu-mini-spr
  checkpoint_every: 5000
  sac.hidden_units: 256         # paper 1024 (T6); as cpu-mini-spr
  sac.batch_size: 256           # paper 512 (T3); as cpu-mini-spr
  pebble.num_unsup_steps: 4000  # paper 9000 (Sec. 5); as cpu-mini-spr
  pebble.session_every: 4000    # paper K = 20k (T4); as cpu-mini-spr: sessions at 5k, 9k, ..., 41k
  pebble.queries_per_session: 5 # M = 5 (T4, 50 queries); stated so that the longer run cannot change it
  # reed.*: not overridden: Paper T5 walker (SGD lr 1e-3, batch 12, 20 epochs, k = 1)
methods:
  sac: {algo: sac}
  pebble: {algo: pebble}
  reed-contrastive: {algo: pebble, aux: reed-contrastive}
grid:                           # seed first: runs go seed by seed, so a partial sweep has whole seeds
  - seed: [0, 1, 2, 3, 4]
    task: [walker-walk]
    method: [pebble, reed-contrastive, sac]
    feedback: [50]
    teacher: [oracle]
  - seed: [5, 6, 7, 8, 9]
    task: [walker-walk]
    method: [pebble, reed-contrastive]
    feedback: [50]
    teacher: [oracle]
