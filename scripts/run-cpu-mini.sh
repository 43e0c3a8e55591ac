#!/usr/bin/env bash
# Runs (or resumes) the cpu-mini protocol: 2 runs at a time, one thread each.
# Safe to kill and re-run at any point: finished runs are skipped, the others resume.
# Then: .venv/bin/reedrl report runs/cpu-mini --out benchmarks/results/cpu-mini
set -euo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
.venv/bin/python -m reedrl sweep benchmarks/protocols/cpu-mini.yaml --workers 2 --threads 1 "$@"
