# cpu-mini-spr-mlreed: cpu-mini-spr's contrastive REED (cpu-mini-spr.yaml, method
# reed-contrastive) at --profile mlreed, the REED authors' code's own values (issue 28, item 2).
# On walker-walk the profile changes two values of the paper profile's: the NT-Xent temperature
# 0.005 -> 0.5 (ml-reed reed/experiment_configs/tasks/walker_walk.yaml contrastive_reed.temperature)
# and the SPR comparison width 5 -> 256 (ml-reed reed/experiment_configs/train_REED.yaml
# self_future_consistency_comparison_hidden_size); everything else is cpu-mini-spr's, value for
# value (the base below is its base), so its reed-contrastive runs (seeds 0-9) are the paper-
# profile arm of the comparison and its SAC reference (cpu-mini's) normalises both.
#
# The method is named reed-contrastive-mlreed: its run directories
# (walker-walk/reed-contrastive-mlreed-fb50-oracle-sN) and its label never meet cpu-mini-spr's
# (walker-walk/reed-contrastive-fb50-oracle-sN, label reed-contrastive), so both sets can be
# reported side by side, e.g. reedrl report runs/cpu-mini-spr runs/cpu-mini-spr-mlreed --out OUT
# (with --method-names derived, runs deriving the same name keep their labels apart).
#
#   bash scripts/run-cpu-mini.sh cpu-mini-spr-mlreed    # resumable; 10 runs
name: cpu-mini-spr-mlreed
out: runs/cpu-mini-spr-mlreed
profile: mlreed
base:
  steps: 50000                  # paper 500k (T3); as cpu-mini
  eval_every: 5000              # B-Pref 10k; as cpu-mini
  eval_episodes: 5              # B-Pref 10; as cpu-mini
  checkpoint_every: 5000
  sac.hidden_units: 256         # paper 1024 (T6); as cpu-mini
  sac.batch_size: 256           # paper 512 (T3); as cpu-mini
  pebble.num_unsup_steps: 4000  # paper 9000 (Sec. 5); as cpu-mini
  pebble.session_every: 4000    # paper K = 20k (T4); as cpu-mini
  # reed.*: the mlreed profile's walker row (temperature 0.5, comparison_units 256); the rest is
  # Paper T5 walker (SGD lr 1e-3, batch 12, 20 epochs, k = 1), as ml-reed's walker config
methods:
  reed-contrastive-mlreed: {algo: pebble, aux: reed-contrastive}
grid:                           # seed first: runs go seed by seed, so a partial sweep has whole seeds
  seed: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  task: [walker-walk]
  method: [reed-contrastive-mlreed]
  feedback: [50]                # M = 5 per session (T4)
  teacher: [oracle]
