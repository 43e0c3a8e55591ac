#!/usr/bin/env bash
# Writes a CPU protocol's report: bash scripts/report-cpu-mini.sh [PROTOCOL]
# PROTOCOL: cpu-mini (default) or cpu-mini-spr (benchmarks/protocols/PROTOCOL.yaml). Output in
# benchmarks/results/PROTOCOL/: tables, curves, stability, rliable aggregates and performance
# profiles, and COMMAND.md (the commands, the commits of the runs, the machine, the compute time).
#
# The report is built from benchmarks/results/PROTOCOL/runs/, the committed logs of the finished
# runs (configs and metric files; no checkpoints, TensorBoard events or reward weights), which
# this script first refreshes from runs/PROTOCOL/. So anyone can regenerate the committed tables
# from a clone (tests/experiments/test_committed_results.py does). cpu-mini-spr reuses cpu-mini's
# SAC runs as its reference (its protocol file says why): their logs are copied in.
set -euo pipefail
cd "$(dirname "$0")/.."
protocol="${1:-cpu-mini}"
[ -f "benchmarks/protocols/$protocol.yaml" ] || { echo "report-cpu-mini.sh: no benchmarks/protocols/$protocol.yaml" >&2; exit 2; }
out="benchmarks/results/$protocol"
logs="$out/runs"
copy_logs() {  # copy_logs FROM_ROOT [NAME_GLOB]: finished runs' logs into $logs
  local root="$1" glob="${2:-*}"
  for summary in "$root"/*/$glob/summary.json; do
    [ -f "$summary" ] || continue
    run="$(dirname "$summary")"
    dest="$logs/${run#"$root"/}"
    mkdir -p "$dest"
    for file in config.json eval.csv episodes.csv sessions.csv reward_probe.csv preferences.log sittings.jsonl summary.json; do
      [ -f "$run/$file" ] && cp "$run/$file" "$dest/"
    done
  done
}
copy_logs "runs/$protocol"
if [ "$protocol" = cpu-mini-spr ]; then copy_logs benchmarks/results/cpu-mini/runs "sac-s*"; fi
# Eq. 6 over all evaluations (the paper) and from 10k: at 5k PEBBLE has only explored (and
# SAC returns ~25), a ratio of ~6 that would dominate a 10-point curve.
.venv/bin/python -m reedrl report "$logs" --method-names derived --out "$out"
.venv/bin/python -m reedrl report "$logs" --method-names derived --out "$out/from-10k" --from-step 10000
# The same statistics of each run's final evaluation (its final return over SAC's there).
.venv/bin/python -m reedrl report "$logs" --method-names derived --out "$out/final" --final-evaluation
if [ "$protocol" = cpu-mini ]; then
  # cpu-mini's PEBBLE, RUNE and REED runs predate the reset-update fix (ec8c4e9, issue 10 fault
  # 2); its PEBBLE + SAF, MRN, SURF and combination runs do not. post-fix/ sets the latter
  # against cpu-mini-spr's PEBBLE and PEBBLE + SAF (10 seeds each: the same configs, REED's
  # fields aside, run after the fix), with cpu-mini's SAC as the reference. post-fix/RUNS lists
  # the run directories, so the tables regenerate from them (test_committed_results.py).
  spr=benchmarks/results/cpu-mini-spr/runs/walker-walk
  mkdir -p "$out/post-fix"
  shopt -s nullglob
  for run in "$logs"/walker-walk/{sac,mrn,surf,reed-contrastive-surf-rune}-* "$spr"/pebble-fb50-* "$spr"/pebble-saf-fb50-*; do
    if [ -f "$run/summary.json" ]; then echo "$run"; fi
  done > "$out/post-fix/RUNS"
  shopt -u nullglob
  mapfile -t post_fix < "$out/post-fix/RUNS"
  .venv/bin/python -m reedrl report "${post_fix[@]}" --method-names derived --out "$out/post-fix"
  .venv/bin/python -m reedrl report "${post_fix[@]}" --method-names derived --out "$out/post-fix/from-10k" --from-step 10000
  .venv/bin/python -m reedrl report "${post_fix[@]}" --method-names derived --out "$out/post-fix/final" --final-evaluation
fi
.venv/bin/python - "$protocol" "$out" <<'PY'
import json, os, platform, sys, time
from collections import Counter
from pathlib import Path
from reedrl.sweeps.spec import SweepSpec, expand
from reedrl.runs.rundir import read_sittings
from reedrl.utils.machine import cpu_model
protocol, out = sys.argv[1], Path(sys.argv[2])
logs = out / "runs"
# Counted from the committed logs (every finished run, whichever machine made it) plus the
# unfinished runs under runs/PROTOCOL.
def run_dirs(root):
    return {p.parent.relative_to(root): p.parent for p in Path(root).rglob("config.json")
            if "reedrl_run" in json.loads(p.read_text())} if Path(root).is_dir() else {}
done = {name: path for name, path in run_dirs(logs).items() if (path / "summary.json").is_file()}
unfinished = {name: path for name, path in run_dirs(f"runs/{protocol}").items()
              if name not in done and not (path / "summary.json").is_file()}
runs = [*done.values(), *unfinished.values()]
# The commit each run started from, and those it resumed from (recorded since 2026-12-17).
commits = sorted({json.loads((r / "config.json").read_text()).get("git_commit") or "unknown" for r in runs}
                 | {s["git_commit"] or "unknown" for r in runs for s in read_sittings(r)})
hours = sum(json.loads((r / "summary.json").read_text())["wall_time_s"] for r in done.values()) / 3600
protocol_size = len(expand(SweepSpec.load(Path(f"benchmarks/protocols/{protocol}.yaml"))))
reference = ", plus cpu-mini's 5 SAC runs as the reference, counted here" if protocol == "cpu-mini-spr" else ""
cpu = cpu_model()
# Each run's sittings (start and resumes) name their machine; runs started before sittings were
# recorded (2026-12-17) have none, and their times may come from either machine kind.
sittings = Counter()
unrecorded = 0
for r in done.values():
    records = read_sittings(r)
    unrecorded += not records or records[0]["resumed"]  # its first sitting(s) predate the records
    sittings.update(record["machine"]["cpu"] for record in records)
machines = "; ".join(f"{name} ({count} sitting{'s' * (count != 1)})" for name, count in sorted(sittings.items()))
machines = ", ".join(part for part in (machines, f"{unrecorded} finished runs with sittings before machines were recorded" if unrecorded else "") if part)
(out / "COMMAND.md").write_text(f"""# {protocol}: how these results were made

```bash
bash scripts/run-cpu-mini.sh {protocol}     # reedrl sweep benchmarks/protocols/{protocol}.yaml --workers 2 --threads 1
bash scripts/report-cpu-mini.sh {protocol}  # copies the finished runs' logs to {out}/runs, then
                                    # reedrl report {out}/runs --method-names derived --out {out}  (and --from-step 10000 into {out}/from-10k,
                                    # --final-evaluation into {out}/final)
```

- runs: {len(done)} finished of {len(runs)} started (the protocol has {protocol_size}{reference}); unfinished runs are not in the tables
- reedrl commits the runs started or resumed from: {", ".join(c[:12] for c in commits)}
- machines of the finished runs' sittings (each start and resume, recorded since 2026-12-17): {machines or "none finished"}
- report written on: {cpu}, {os.cpu_count()} logical cores, {platform.platform()}, Python {platform.python_version()}
- compute: {hours:.2f} h of run wall time summed over the finished runs; with 2 runs at a time (1 thread
  each) that is about {hours / 2:.1f} h of wall time (the sweep ran in several sittings, resuming in between)
- report written: {time.strftime("%Y-%m-%d %H:%M:%S")}
""")
print(f"written: {out / 'COMMAND.md'}")
PY
