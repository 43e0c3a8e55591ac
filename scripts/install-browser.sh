#!/usr/bin/env bash
# Installs Debian's Chromium for the browser tests of the human labelling page (tests/human),
# which Playwright drives through its executable_path: no `playwright install`, no browser
# download outside the system's package manager. Needs root (or sudo) and apt-get; does
# nothing when a Chromium is already there. REEDRL_CHROMIUM may name another binary.
set -euo pipefail
for candidate in "${REEDRL_CHROMIUM:-}" /usr/lib/chromium/chromium "$(command -v chromium || true)"; do
  if [ -n "$candidate" ] && [ -x "$candidate" ]; then
    echo "chromium: $candidate"
    exit 0
  fi
done
if ! command -v apt-get >/dev/null; then
  echo "install-browser: no apt-get here; install Chromium and set REEDRL_CHROMIUM" >&2
  exit 1
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends chromium >/dev/null
echo "chromium: $(command -v chromium)"
