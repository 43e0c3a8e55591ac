#!/usr/bin/env bash
# B-Pref's own PrefPPO (rll-research/BPref train_PrefPPO.py on its Stable-Baselines3 fork) on DMC
# walker-walk, CPU only, at reedrl's cpu-mini PrefPPO settings under --profile bpref; writes
# OUTDIR/curve.csv (step, eval_return, feedback_used) from B-Pref's own eval log, the harness's
# deterministic evaluation (OUTDIR/det_eval.csv) and B-Pref's own logs (OUTDIR/bpref/...).
#
# Usage: benchmarks/harness/bpref-prefppo/run.sh SEED OUTDIR [bpref_prefppo.py options]
#   e.g.  BPREF_GIT_DIR=... run.sh 0 runs/bpref-prefppo/s0                 # the cpu-mini run (192k steps)
#         BPREF_GIT_DIR=... run.sh 0 /tmp/smoke --steps 8000 --eval-every 4000 --eval-episodes 1 \
#               --set n-envs=8 --set n-steps=250 --set unsuper-step=2000 --set re-num-interaction=2000   # smoke test
#   options: --steps N --eval-every N --eval-episodes N --reedrl-config CONFIG.json --no-det-eval
#            --validate-args --set FLAG=VALUE --dry-run (see --help)
#
# Environment:
#   BPREF_GIT_DIR  git dir of rll-research/BPref (required unless BPREF_SRC is set); BPREF_REV (default HEAD)
#   BPREF_SRC      alternatively a plain checkout of it
#   BPREF_VENV     venv to run in (default ${XDG_CACHE_HOME:-~/.cache}/bpref-prefppo-venv; made when missing:
#                  torch 2.13 CPU, dm-control 1.0.28 / mujoco 3.3.0 as reedrl pins them, numpy < 2.4, scipy,
#                  pandas, cloudpickle, pyyaml, tqdm, termcolor, tensorboard)
#   THREADS        torch threads (default 1)
#   NICE           niceness of the run (default 10)
# The output folder must be new or empty of B-Pref logs: B-Pref's loop cannot resume.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
if [ $# -lt 2 ]; then sed -n '2,12p' "$0" >&2; exit 2; fi
seed=$1; outdir=$2; shift 2
VENV=${BPREF_VENV:-${XDG_CACHE_HOME:-$HOME/.cache}/bpref-prefppo-venv}
THREADS=${THREADS:-1}
NICE=${NICE:-10}
BPREF_REV=${BPREF_REV:-HEAD}
# train_PrefPPO.py's imports: the script, B-Pref's reward model, logger and utils, and its SB3 fork
# (the fork's __init__ imports every algorithm, so the whole package is extracted).
FILES="train_PrefPPO.py reward_model.py logger.py utils.py"

# ---------------------------------------------------------------- venv
if [ ! -x "$VENV/bin/python" ]; then
  echo "run.sh: creating $VENV" >&2
  python3 -m venv "$VENV"
fi
if ! "$VENV/bin/python" -c "import torch, dm_control, scipy, pandas, cloudpickle, termcolor, tqdm, yaml, tensorboard" 2>/dev/null; then
  echo "run.sh: installing packages into $VENV" >&2
  "$VENV/bin/pip" install -q "torch==${BPREF_TORCH:-2.13.0}" "numpy>=1.24,<2.4" scipy "mujoco==3.3.0" \
    "dm-control==1.0.28" pandas cloudpickle pyyaml tqdm termcolor tensorboard >&2
fi

# ---------------------------------------------------------------- B-Pref sources into a temp dir
src=$(mktemp -d -t bpref-prefppo-src.XXXXXX)
trap 'rm -rf "$src"' EXIT
if [ -n "${BPREF_SRC:-}" ]; then
  rev=$(git -C "$BPREF_SRC" rev-parse HEAD 2>/dev/null || echo unknown)
  sb3=$(cd "$BPREF_SRC" && find stable_baselines3 -type f \( -name '*.py' -o -name 'py.typed' \) | sort)
  for f in $FILES $sb3; do mkdir -p "$src/$(dirname "$f")"; cp "$BPREF_SRC/$f" "$src/$f"; done
else
  if [ -z "${BPREF_GIT_DIR:-}" ] || [ ! -d "$BPREF_GIT_DIR" ]; then
    echo "run.sh: set BPREF_GIT_DIR to the git dir of rll-research/BPref (or BPREF_SRC to a checkout)" >&2
    exit 2
  fi
  rev=$(git --git-dir="$BPREF_GIT_DIR" rev-parse "$BPREF_REV")
  sb3=$(git --git-dir="$BPREF_GIT_DIR" ls-tree -r --name-only "$rev" stable_baselines3)
  for f in $FILES $sb3; do mkdir -p "$src/$(dirname "$f")"; git --git-dir="$BPREF_GIT_DIR" show "$rev:$f" >"$src/$f"; done
fi
# The fork's __init__ (and setup.py) read stable_baselines3/version.txt, which B-Pref never committed.
if [ ! -e "$src/stable_baselines3/version.txt" ]; then
  echo "unknown (placeholder written by reedrl's bpref-prefppo harness: B-Pref's repository has no version.txt)" \
    >"$src/stable_baselines3/version.txt"
fi

mkdir -p "$outdir"
if [ -e "$outdir/run.json" ] && ! printf '%s\n' "$@" | grep -qx -- --dry-run; then
  echo "run.sh: $outdir already holds a B-Pref run (run.json); B-Pref's loop does not resume: pick a new OUTDIR" >&2
  exit 2
fi
export OMP_NUM_THREADS=$THREADS MKL_NUM_THREADS=$THREADS OPENBLAS_NUM_THREADS=$THREADS PYTHONDONTWRITEBYTECODE=1
export MUJOCO_GL=${MUJOCO_GL:-disable}
nice -n "$NICE" "$VENV/bin/python" "$here/bpref_prefppo.py" --bpref-src "$src" --bpref-rev "$rev" --seed "$seed" \
  --out "$outdir" --threads "$THREADS" "$@" 2>&1 | tee "$outdir/log.txt"
exit "${PIPESTATUS[0]}"
