#!/usr/bin/env bash
# One command: set up .venv, then a short PEBBLE + contrastive REED run on DMC walker-walk (a few CPU minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
name="demo-$(date +%Y%m%d-%H%M%S)"
.venv/bin/reedrl train walker-walk --algo pebble --aux reed-contrastive --profile demo --out runs --name "$name" "$@"
