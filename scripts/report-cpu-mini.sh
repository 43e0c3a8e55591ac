#!/usr/bin/env bash
# Writes the cpu-mini report into benchmarks/results/cpu-mini/ (tables, curves, stability, rliable
# aggregates and performance profiles) with
# COMMAND.md: the commands, the commits of the runs, the machine and the compute time.
#
# The report is built from benchmarks/results/cpu-mini/runs/, the committed logs of the finished
# runs (configs and metric files; no checkpoints, TensorBoard events or reward weights), which
# this script first refreshes from runs/cpu-mini/. So anyone can regenerate the committed tables
# from a clone (tests/experiments/test_committed_results.py does).
set -euo pipefail
cd "$(dirname "$0")/.."
out=benchmarks/results/cpu-mini
logs="$out/runs"
for summary in runs/cpu-mini/*/*/summary.json; do
  [ -f "$summary" ] || continue
  run="$(dirname "$summary")"
  dest="$logs/${run#runs/cpu-mini/}"
  mkdir -p "$dest"
  for file in config.json eval.csv episodes.csv sessions.csv reward_probe.csv preferences.log summary.json; do
    [ -f "$run/$file" ] && cp "$run/$file" "$dest/"
  done
done
# Eq. 6 over all evaluations (the paper) and from 10k: at 5k PEBBLE has only explored (and
# SAC returns ~25), a ratio of ~6 that would dominate a 10-point curve.
.venv/bin/python -m reedrl report "$logs" --out "$out"
.venv/bin/python -m reedrl report "$logs" --out "$out/from-10k" --from-step 10000
.venv/bin/python - "$out" <<'PY'
import json, math, os, platform, sys, time
import yaml
from pathlib import Path
out = Path(sys.argv[1])
logs = out / "runs"
# Counted from the committed logs (every finished run, whichever machine made it) plus the
# unfinished runs under runs/cpu-mini.
def run_dirs(root):
    return {p.parent.relative_to(root): p.parent for p in Path(root).rglob("config.json")
            if "reedrl_run" in json.loads(p.read_text())} if Path(root).is_dir() else {}
done = {name: path for name, path in run_dirs(logs).items() if (path / "summary.json").is_file()}
unfinished = {name: path for name, path in run_dirs("runs/cpu-mini").items()
              if name not in done and not (path / "summary.json").is_file()}
runs = [*done.values(), *unfinished.values()]
commits = sorted({json.loads((r / "config.json").read_text()).get("git_commit") or "unknown" for r in runs})
hours = sum(json.loads((r / "summary.json").read_text())["wall_time_s"] for r in done.values()) / 3600
grid = yaml.safe_load(Path("benchmarks/protocols/cpu-mini.yaml").read_text())["grid"]
protocol = math.prod(len(v) if isinstance(v, list) else 1 for v in grid.values())
cpu = next((l.split(":", 1)[1].strip() for l in Path("/proc/cpuinfo").read_text().splitlines() if l.startswith("model name")), platform.processor())
(out / "COMMAND.md").write_text(f"""# cpu-mini: how these results were made

```bash
bash scripts/run-cpu-mini.sh        # reedrl sweep benchmarks/protocols/cpu-mini.yaml --workers 2 --threads 1
bash scripts/report-cpu-mini.sh     # copies the finished runs' logs to {out}/runs, then
                                    # reedrl report {out}/runs --out {out}  (and --from-step 10000 into {out}/from-10k)
```

- runs: {len(done)} finished of {len(runs)} started (the protocol has {protocol}); unfinished runs are not in the tables
- reedrl commits of the runs: {", ".join(c[:12] for c in commits)}
- machine: {cpu}, {os.cpu_count()} logical cores, {platform.platform()}, Python {platform.python_version()}
- compute: {hours:.2f} h of run wall time summed over the finished runs; with 2 runs at a time (1 thread
  each) that is about {hours / 2:.1f} h of wall time (the sweep ran in several sittings, resuming in between)
- report written: {time.strftime("%Y-%m-%d %H:%M:%S")}
""")
print(f"written: {out / 'COMMAND.md'}")
PY
