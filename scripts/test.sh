#!/usr/bin/env bash
# Runs the test suite (sets up .venv first when it is missing). Extra args go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || bash scripts/install.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}"
# Tests run in REEDRL_TEST_WORKERS processes (pytest-xdist; default 2, one per core of the
# target machine; 0 runs them in this process), each with one torch/OpenMP thread: two
# processes with two spinning OpenMP threads each on two cores run 10x slower, not faster.
workers="${REEDRL_TEST_WORKERS:-2}"
if [ "$workers" -gt 0 ]; then
  export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" MKL_NUM_THREADS="${MKL_NUM_THREADS:-1}"
  # worksteal: an idle worker takes queued tests from the busy one, so the minutes-long
  # learning tests do not leave one core idle at the end.
  exec .venv/bin/python -m pytest -q -n "$workers" --dist worksteal "$@"
fi
exec .venv/bin/python -m pytest -q "$@"
