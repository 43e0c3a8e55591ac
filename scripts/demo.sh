#!/usr/bin/env bash
# One command: set up .venv, then a short PEBBLE run on DMC walker-walk (a few CPU minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
name="demo-$(date +%Y%m%d-%H%M%S)"
.venv/bin/reedrl train walker-walk --algo pebble --profile demo --out runs --name "$name" "$@"
