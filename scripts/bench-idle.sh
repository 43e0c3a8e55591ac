#!/usr/bin/env bash
# The speed figures the open issues ask for, measured on an idle machine in one go:
#   bash scripts/bench-idle.sh [SWEEP_PGID]
# SWEEP_PGID (optional): the process group of a running sweep, paused (SIGSTOP) for the
# measurements and resumed afterwards (its runs lose nothing). Anything else running makes the
# 2-thread figures meaningless (OpenMP threads spin): the harnesses warn in their tables.
# Writes benchmarks/results/{ppo_loop,sb3_ppo_sync,sb3_ppo_sharded,bpref_side_by_side}.json and
# the baselines section of throughput.json. About 40 min on an idle 2-core machine.
# Needs ../shared/bench (the side-by-side harnesses; the SB3 one through benchmarks/harness/, which maps its PPO keys) and a B-Pref mirror for the B-Pref figures
# (BPREF_GIT_DIR, default /work/.mirror/rll-research+BPref/repo: `fetch github:rll-research/BPref`).
set -euo pipefail
cd "$(dirname "$0")/.."
results=benchmarks/results
bench=../shared/bench
pgid="${1:-}"
if [ -n "$pgid" ]; then
  kill -STOP -- "-$pgid"
  trap 'kill -CONT -- "-$pgid"' EXIT
fi
export MUJOCO_GL="${MUJOCO_GL:-egl}"
BPREF_GIT_DIR="${BPREF_GIT_DIR:-/work/.mirror/rll-research+BPref/repo}"
VENV="${VENV:-$HOME/.cache/reedrl-sb3-venv}"
export VENV

bash benchmarks/harness/sb3_side_by_side.sh --only ppo --ppo-iterations 4 --json "$results/sb3_ppo_sync.json"
bash benchmarks/harness/sb3_side_by_side.sh --only ppo --ppo-iterations 4 --reedrl-ppo-set prefppo.vector_env=sharded \
  --json "$results/sb3_ppo_sharded.json"
bash benchmarks/harness/sb3_side_by_side.sh --only sac --json "$results/sb3_sac.json"
if [ -d "$BPREF_GIT_DIR" ]; then
  BPREF_GIT_DIR="$BPREF_GIT_DIR" "$bench/bpref/side_by_side.sh" --json "$results/bpref_side_by_side.json"
else
  echo "bench-idle: no B-Pref mirror at $BPREF_GIT_DIR: B-Pref figures skipped" >&2
fi
.venv/bin/python benchmarks/ppo_loop.py
.venv/bin/python benchmarks/throughput.py --only baselines
