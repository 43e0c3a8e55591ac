#!/usr/bin/env bash
# Runs (or resumes) a CPU protocol: bash scripts/run-cpu-mini.sh [PROTOCOL] [sweep args...]
# PROTOCOL: cpu-mini (default) or cpu-mini-spr, a file benchmarks/protocols/PROTOCOL.yaml.
# 2 runs at a time, one thread each (--workers 1 while testing beside it).
# Safe to kill and re-run at any point: finished runs are skipped, the others resume. Runs
# finished in an earlier session whose logs are committed (benchmarks/results/PROTOCOL/runs/)
# are put back under runs/PROTOCOL first, so the sweep skips them on a fresh checkout too, and
# unfinished runs carried from an earlier session (scripts/carry_runs.py pack, committed under
# benchmarks/results/PROTOCOL/unfinished/) are put back at their checkpoint, so they resume.
# Then: bash scripts/report-cpu-mini.sh PROTOCOL
set -euo pipefail
cd "$(dirname "$0")/.."
protocol=cpu-mini
if [ $# -gt 0 ] && [ -f "benchmarks/protocols/$1.yaml" ]; then protocol="$1"; shift; fi
export MUJOCO_GL="${MUJOCO_GL:-egl}"
# With the kernel's autogroup scheduling (Debian's default), `nice` only orders processes
# within one session: a sweep started under setsid/nohup in its own session still takes half of
# the CPU from the tests beside it. Lowering the session group's own priority fixes that.
if [ -w /proc/self/autogroup ]; then echo 19 > /proc/self/autogroup 2>/dev/null || true; fi
committed="benchmarks/results/$protocol/runs"
if [ -d "$committed" ]; then
  for summary in "$committed"/*/*/summary.json; do
    [ -f "$summary" ] || continue
    run="$(dirname "$summary")"
    dest="runs/$protocol/${run#"$committed"/}"
    [ -f "$dest/summary.json" ] && continue
    mkdir -p "$dest" && cp "$run"/* "$dest/"
  done
fi
.venv/bin/python scripts/carry_runs.py unpack "$protocol"
.venv/bin/python -m reedrl sweep "benchmarks/protocols/$protocol.yaml" --workers 2 --threads 1 "$@"
