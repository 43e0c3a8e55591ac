#!/usr/bin/env bash
# Makes the CPU protocols' progress durable, for a commit (at a session's end, or any time):
#   bash scripts/save-sweeps.sh [PROTOCOL ...]    # default: cpu-mini cpu-mini-spr
# Pauses every running scripts/run-cpu-mini.sh (SIGSTOP of its process group, so no checkpoint
# changes while it is packed), writes each protocol's report from its finished runs
# (scripts/report-cpu-mini.sh) and packs its unfinished runs (scripts/carry_runs.py pack), then
# lets the sweeps go on. Then commit: git add -A benchmarks/results && git commit.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -gt 0 ] || set -- cpu-mini cpu-mini-spr
groups=$(for pid in $(pgrep -f "scripts/run-cpu-mini.sh" || true); do ps -o pgid= -p "$pid" || true; done | sort -u)
for group in $groups; do kill -STOP -- "-$group"; done
trap 'for group in $groups; do kill -CONT -- "-$group" 2>/dev/null || true; done' EXIT
for protocol in "$@"; do
  bash scripts/report-cpu-mini.sh "$protocol"
  .venv/bin/python scripts/carry_runs.py pack "$protocol"
done
