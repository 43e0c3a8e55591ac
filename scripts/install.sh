#!/usr/bin/env bash
# Creates .venv in the repository and installs reedrl with its test tools.
# torch is pinned first so that pip does not pull a multi-GB CUDA build where a CPU wheel is
# available (any torch >=2.2,<2.15 works; set REEDRL_TORCH to choose another).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip 2>/dev/null || true
if ! .venv/bin/python -c "import torch" 2>/dev/null; then
  .venv/bin/python -m pip install --quiet "torch==${REEDRL_TORCH:-2.13.0}"
fi
.venv/bin/python -m pip install --quiet -e '.[dev]'
echo "reedrl installed in $(pwd)/.venv"
