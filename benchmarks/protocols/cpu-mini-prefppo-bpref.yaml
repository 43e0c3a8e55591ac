# cpu-mini-prefppo-bpref: cpu-mini's PrefPPO (cpu-mini.yaml, method prefppo) at --profile bpref,
# B-Pref's own train_PrefPPO.py settings and loop (issue 28, item 3): clip 0.4 decaying to 0,
# minibatch 64, gSDE (sample every 4 steps), reward lr 3e-4, reward batch 128, 100 reward epochs
# with the 0.97 stop, and B-Pref's loop options (pebble.recent_episodes 0, reference_episodes
# 100, prefppo.sessions_at_episode_ends, prefppo.reward_normalized_obs,
# ppo.truncation_as_terminal; src/reedrl/runs/presets.py BPREF_PPO_PRESETS). The length, the
# evaluations and K are cpu-mini's prefppo method's, value for value (the base below is cpu-mini's
# base; the profile's 4M steps are overridden to 192k like the paper profile's 500k there).
#
# With the profile's session timing a session after the first waits for a rollout that ends an
# episode (every 32k steps: 32 envs x 1000-step episodes, 500-step rollouts), so the runs hold 6
# sessions (32k, 64k, ..., 192k) and spend 30 of the 50 queries, as B-Pref's own loop does at
# these settings.
#
# The other side of the comparison is B-Pref's own code at the same settings:
# benchmarks/harness/bpref-prefppo/ (run.sh SEED OUTDIR, compare.py; its README maps every field
# below to a train_PrefPPO.py flag).
#
# The method is named prefppo-bpref: its run directories (walker-walk/prefppo-bpref-fb50-oracle-sN)
# never meet cpu-mini's (walker-walk/prefppo-fb50-oracle-sN), so both can be reported side by side.
#
#   reedrl sweep benchmarks/protocols/cpu-mini-prefppo-bpref.yaml --dry-run   # list the runs
#   reedrl sweep benchmarks/protocols/cpu-mini-prefppo-bpref.yaml             # resumable; 5 runs
name: cpu-mini-prefppo-bpref
out: runs/cpu-mini-prefppo-bpref
profile: bpref
base:                           # cpu-mini's base (only eval_episodes and checkpoint_every reach PrefPPO)
  steps: 50000
  eval_every: 5000
  eval_episodes: 5              # B-Pref 10; as cpu-mini
  checkpoint_every: 5000
  sac.hidden_units: 256
  sac.batch_size: 256
  pebble.num_unsup_steps: 4000
  pebble.session_every: 4000
  reed.epochs: 5
  reed.batch_size: 128
  reed.optimizer: adam
  reed.lr: 0.0001
methods:
  # cpu-mini.yaml's prefppo method, unchanged (steps 192k = 12 rollouts of 32 envs x 500 steps)
  prefppo-bpref: {algo: prefppo, overrides: {steps: 192000, eval_every: 32000, pebble.session_every: 16000,
                                             prefppo.vector_env: sync}}
grid:                           # seed first: runs go seed by seed, so a partial sweep has whole seeds
  seed: [0, 1, 2, 3, 4]
  task: [walker-walk]
  method: [prefppo-bpref]
  feedback: [50]                # M = 5 per session (T4), as cpu-mini
  teacher: [oracle]
