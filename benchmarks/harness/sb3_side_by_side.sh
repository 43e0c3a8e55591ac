#!/usr/bin/env bash
# The shared SB3 side-by-side harness (../shared/bench/sb3) with reedrl's PPO keys mapped:
#   bash benchmarks/harness/sb3_side_by_side.sh [--reedrl-ppo-set KEY=VALUE ...] [side_by_side.sh options]
# The harness is read-only and names reedrl's PPO settings by guessed keys (ppo.n_envs, ppo.lr,
# ppo.discount, ...), so its reedrl PPO side is refused. This copies it to a temporary folder and
# replaces only its REEDRL_PPO_SET block with the same values under reedrl's real keys
# (benchmarks/harness/ppo_keys.py), plus prefppo.normalize_obs=false (the SB3 side has no
# VecNormalize) and any --reedrl-ppo-set KEY=VALUE (e.g. prefppo.vector_env=sharded). The SB3
# side and every measurement are the harness's own, unchanged.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
shared=${SB3_HARNESS:-$repo/../shared/bench/sb3}
extra=()
args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --reedrl-ppo-set) extra+=("$2"); shift 2 ;;
    *) args+=("$1"); shift ;;
  esac
done
copy=$(mktemp -d /tmp/sb3-harness.XXXXXX)
trap 'rm -rf "$copy"' EXIT
cp "$shared"/* "$copy"/
chmod u+w "$copy"/*
python3 "$here/ppo_keys.py" "$copy/sb3_bench.py" "${extra[@]}"
REEDRL_DIR="${REEDRL_DIR:-$repo}" bash "$copy/side_by_side.sh" "${args[@]}"
