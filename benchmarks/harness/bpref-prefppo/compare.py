"""B-Pref's own PrefPPO (run.sh outputs) vs reedrl's ``--profile bpref --algo prefppo`` runs: settings, curves, statistics.

  .venv/bin/python benchmarks/harness/bpref-prefppo/compare.py --bpref RUNS_OR_PARENT ... \\
      --reedrl RUNS_OR_PARENT_OR_CONFIG ... [--pattern GLOB] [--settings-only] [--json OUT]

--bpref: run.sh output folders (each with run.json, curve.csv and det_eval.csv), or a folder
  holding them; for --settings-only also a --dry-run's OUTDIR (dry_run.json) or that file.
--reedrl: reedrl run dirs (each with config.json, eval.csv and episodes.csv) or a folder holding
  them (subfolders matching --pattern, default 'prefppo-bpref-fb*-s*', whose config is PrefPPO);
  for --settings-only also a config.json or a ``reedrl train ... --print-config`` output file.

Prints
1. the settings check: every field of each reedrl run's config.json against the B-Pref run's
   ``effective`` (read back from B-Pref's built objects) where mapping.py maps it; the fields
   reedrl fixes in code (mapping.FIXED) against B-Pref's; then every config field mapping.py does
   not map, with its reason (mapping.NOT_MAPPED), and any field found in no table (UNEXPLAINED);
2. for each of two measures, the per-step mean (s.d.) of both sides and the feedback used, then,
   over the steps every run has, the final return and the mean over the evaluations: the means,
   difference B-Pref - reedrl, Welch's t-test and a bootstrap 95% CI of the difference (runs
   resampled within each side), the IQM of each side with its 95% stratified-bootstrap interval
   and the probability of improvement P(B-Pref > reedrl) with its 95% interval (reedrl's
   reedrl.reports.stats, rliable's estimators):
   - "training episodes": B-Pref's own evaluation log (its eval.csv true_episode_reward: the mean
     true return of the training episodes that end at that step; curve.csv) against the mean of
     the same episodes in reedrl's episodes.csv;
   - "deterministic evaluation": the harness's (det_eval.csv: eval_episodes episodes of the mean
     action every eval_every steps, reedrl's protocol) against reedrl's eval.csv.
Run it with reedrl's venv (numpy, scipy, rliable and reedrl's stats module).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import mapping  # noqa: E402

try:
    from reedrl.reports import stats
except ImportError:  # run from a checkout without reedrl installed
    sys.path.insert(0, str(HERE.parents[2] / "src"))
    from reedrl.reports import stats


# ------------------------------------------------------------------ inputs
def find_dirs(paths: list[Path], markers: tuple[str, ...], pattern: str) -> list[Path]:
    found: list[Path] = []
    for p in paths:
        if p.is_file() or any((p / m).exists() for m in markers):
            found.append(p)
            continue
        sub = sorted(d for d in p.glob(pattern) if d.is_dir() and any((d / m).exists() for m in markers))
        if not sub:
            raise SystemExit(f"compare.py: no {' or '.join(markers)} in {p} or its subfolders matching {pattern!r}")
        found.extend(sub)
    return found


def bpref_effective(run: Path) -> dict | None:
    for candidate in ([run] if run.is_file() else [run / "run.json", run / "dry_run.json"]):
        if candidate.is_file():
            data = json.loads(candidate.read_text())
            if "effective" in data:
                return data["effective"]
    return None


def reedrl_config(run: Path) -> dict:
    path = run if run.is_file() else run / "config.json"
    data = json.loads(path.read_text())
    return mapping.flatten(data.get("config", data))


def read_rows(path: Path) -> list[dict]:
    with path.open() as f:
        return list(csv.DictReader(f))


def bpref_curves(run: Path) -> tuple[dict, dict]:
    """({step: (return, feedback)} of B-Pref's own log, the same of the harness's evaluation)."""
    own = {int(r["step"]): (float(r["eval_return"]), _num(r["feedback_used"])) for r in read_rows(run / "curve.csv")}
    det = {}
    if (run / "det_eval.csv").exists():
        det = {int(r["step"]): (float(r["eval_return"]), _num(r["feedback_used"])) for r in read_rows(run / "det_eval.csv")}
    return own, det


def reedrl_curves(run: Path) -> tuple[dict, dict]:
    """({step: (mean training-episode return, feedback)}, {step: (eval_return, feedback)})."""
    det = {int(float(r["step"])): (float(r["eval_return"]), _num(r["feedback_used"])) for r in read_rows(run / "eval.csv")}
    sessions = []
    if (run / "sessions.csv").exists():
        sessions = sorted((int(float(r["step"])), _num(r.get("feedback/used", "nan"))) for r in read_rows(run / "sessions.csv"))
    episodes: dict[int, list[float]] = defaultdict(list)
    if (run / "episodes.csv").exists():
        for r in read_rows(run / "episodes.csv"):
            episodes[int(float(r["step"]))].append(float(r["return"]))

    def feedback_at(step: int) -> float:  # sessions up to and including this step (B-Pref logs after its session)
        used = [f for s, f in sessions if s <= step]
        return used[-1] if used else 0.0

    own = {step: (float(np.mean(v)), feedback_at(step)) for step, v in sorted(episodes.items())}
    return own, det


def _num(text: str) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")


def is_prefppo(run: Path) -> bool:
    return reedrl_config(run).get("algo") == "prefppo"


# ------------------------------------------------------------------ settings check
def same(a: object, b: object) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, bool) or isinstance(b, bool):
        return a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def expected(field: str, value: object, flat: dict) -> object:
    """What B-Pref's effective value must be for reedrl's ``value`` of ``field``."""
    if field == "prefppo.vector_env" and value in ("auto", "sharded", "async"):
        return "sync"  # reedrl: auto/sharded/async give exactly sync's episodes; B-Pref's DummyVecEnv is sync
    if field == "device" and value == "auto":
        return "cpu"  # no GPU on the machines these run on
    return value


def settings_check(bpref_runs: list[Path], reedrl_runs: list[Path]) -> dict:
    mismatches: dict[str, dict] = {}
    info: dict[str, dict] = {}
    fixed_bad: dict[str, dict] = {}
    not_mapped: dict[str, str] = {}
    unexplained: dict[str, set] = {}
    unchecked = []
    checked_fields: set[str] = set()

    def note(target: dict, key: str, got: object, want: object) -> None:
        target.setdefault(key, {"bpref": set(), "reedrl": set()})
        target[key]["bpref"].add(json.dumps(got, default=str))
        target[key]["reedrl"].add(json.dumps(want, default=str))

    for b in bpref_runs:
        effective = bpref_effective(b)
        if effective is None:
            unchecked.append(str(b))
            continue
        for key, (want, _why) in mapping.FIXED.items():
            got = effective.get(key, "(not recorded)")
            if not same(got, want):
                note(fixed_bad, key, got, want)
        for r in reedrl_runs:
            flat = reedrl_config(r)
            for field, value in sorted(flat.items()):
                if field in mapping.CPU_MINI:
                    checked_fields.add(field)
                    want = expected(field, value, flat)
                    got = effective.get(field, "(not recorded)")
                    if not same(got, want):
                        note(info if field in mapping.INFO_ONLY else mismatches, field, got, want)
                elif (reason := mapping.not_mapped_reason(field)) is not None:
                    not_mapped[field] = reason
                else:
                    unexplained.setdefault(field, set()).add(json.dumps(value, default=str))
            for field in mapping.CPU_MINI:
                if field not in flat:
                    note(mismatches, field, effective.get(field), "(not in reedrl's config)")

    def listed(d: dict) -> dict:
        return {k: {s: sorted(v) for s, v in x.items()} for k, x in d.items()}

    return {"mismatches": listed(mismatches), "info": listed(info), "fixed_mismatches": listed(fixed_bad),
            "not_mapped": dict(sorted(not_mapped.items())), "unexplained": {k: sorted(v) for k, v in sorted(unexplained.items())},
            "unchecked_bpref_runs": unchecked, "mapped_fields": sorted(checked_fields), "fixed_fields": sorted(mapping.FIXED)}


def print_settings(check: dict, n_bpref: int) -> bool:
    ok = True
    if len(check["unchecked_bpref_runs"]) == n_bpref:
        print("settings: NOT CHECKED (no B-Pref run.json / dry_run.json)")
        return False
    n = len(check["mapped_fields"])
    if check["mismatches"]:
        ok = False
        print(f"SETTINGS DIFFER in {len(check['mismatches'])} of {n} mapped fields:")
        for key, d in check["mismatches"].items():
            print(f"  {key}: B-Pref {', '.join(d['bpref'])}  reedrl {', '.join(d['reedrl'])}")
    else:
        print(f"settings: all {n} mapped fields agree (B-Pref 'effective', read from its objects, vs reedrl's config)")
    for key, d in check["info"].items():
        print(f"  (info, no effect on the algorithm) {key}: B-Pref {', '.join(d['bpref'])}  reedrl {', '.join(d['reedrl'])}")
    if check["fixed_mismatches"]:
        ok = False
        print(f"FIXED-IN-CODE VALUES DIFFER in {len(check['fixed_mismatches'])} of {len(check['fixed_fields'])}:")
        for key, d in check["fixed_mismatches"].items():
            print(f"  {key}: B-Pref {', '.join(d['bpref'])}  reedrl (in code) {', '.join(d['reedrl'])}")
    else:
        print(f"fixed in code: all {len(check['fixed_fields'])} agree ({', '.join(check['fixed_fields'])})")
    print(f"not mapped ({len(check['not_mapped'])} config fields, each with its reason in mapping.NOT_MAPPED):")
    by_reason: dict[str, list[str]] = defaultdict(list)
    for field, reason in check["not_mapped"].items():
        by_reason[reason].append(field)
    for reason, fields in by_reason.items():
        shown = ", ".join(fields) if len(fields) <= 4 else f"{', '.join(fields[:3])}, ... ({len(fields)} fields)"
        print(f"  {shown}: {reason}")
    if check["unexplained"]:
        ok = False
        print(f"UNEXPLAINED: {len(check['unexplained'])} config fields neither mapped nor listed in mapping.NOT_MAPPED:")
        for field, values in check["unexplained"].items():
            print(f"  {field} = {', '.join(values)}")
    else:
        print("unexplained fields: none")
    if check["unchecked_bpref_runs"]:
        print(f"  not checked (no run.json): {', '.join(check['unchecked_bpref_runs'])}")
    return ok


# ------------------------------------------------------------------ statistics
def welch(a: np.ndarray, b: np.ndarray) -> dict:
    out: dict[str, float | None] = {"t": None, "df": None, "p": None}
    if len(a) < 2 or len(b) < 2:
        return out
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    if va + vb == 0:
        return out
    t = (a.mean() - b.mean()) / math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    out.update(t=float(t), df=float(df))
    from scipy import stats as scipy_stats

    out["p"] = float(2 * scipy_stats.t.sf(abs(t), df))
    return out


def bootstrap_ci(a: np.ndarray, b: np.ndarray, n_boot: int, seed: int) -> tuple[float, float] | None:
    if len(a) < 2 or len(b) < 2:
        return None
    rng = np.random.default_rng(seed)
    diffs = rng.choice(a, (n_boot, len(a))).mean(1) - rng.choice(b, (n_boot, len(b))).mean(1)
    lo, hi = np.percentile(diffs, [2.5, 97.5])
    return float(lo), float(hi)


def summary(values: np.ndarray) -> str:
    if len(values) == 0:
        return "-"
    sd = f"{values.std(ddof=1):.1f}" if len(values) > 1 else "-"
    return f"{values.mean():7.1f} ({sd})"


def interval_text(iv) -> str:
    return f"{iv.estimate:.1f} [{iv.low:.1f}, {iv.high:.1f}]" if iv.has_interval else f"{iv.estimate:.1f} (one run: no interval)"


def contrast(name: str, a: np.ndarray, b: np.ndarray, n_boot: int, seed: int, key: tuple) -> dict:
    w = welch(a, b)
    ci = bootstrap_ci(a, b, n_boot, seed)
    iqm_a = stats.interval_estimates(a, key=(*key, "bpref"), reps=n_boot)["IQM"]
    iqm_b = stats.interval_estimates(b, key=(*key, "reedrl"), reps=n_boot)["IQM"]
    poi = None
    if len(a) >= 2 and len(b) >= 2:
        poi = stats.probability_of_improvement(a, b, key=(*key, "poi"), reps=n_boot)
    result = {"metric": name, "bpref": a.tolist(), "reedrl": b.tolist(), "bpref_mean": float(a.mean()),
              "reedrl_mean": float(b.mean()), "diff": float(a.mean() - b.mean()), "welch": w, "bootstrap_95ci": ci,
              "iqm_bpref": [iqm_a.estimate, iqm_a.low, iqm_a.high], "iqm_reedrl": [iqm_b.estimate, iqm_b.low, iqm_b.high],
              "p_improvement": None if poi is None else [poi.estimate, poi.low, poi.high]}
    t = "n/a (fewer than 2 runs a side)" if w["t"] is None else (
        f"t = {w['t']:.2f}, df = {w['df']:.1f}" + (f", p = {w['p']:.3f}" if w["p"] is not None else ""))
    ci_text = "n/a" if ci is None else f"[{ci[0]:.1f}, {ci[1]:.1f}]"
    print(f"  {name}:")
    print(f"    B-Pref {summary(a)} n={len(a)}   reedrl {summary(b)} n={len(b)}   difference B-Pref - reedrl {a.mean() - b.mean():+.1f}")
    print(f"    Welch {t};  bootstrap 95% CI of the difference {ci_text} ({n_boot} resamples)")
    print(f"    IQM B-Pref {interval_text(iqm_a)}   IQM reedrl {interval_text(iqm_b)}   (95% stratified bootstrap)")
    print("    P(B-Pref > reedrl) " + ("n/a (fewer than 2 runs a side)" if poi is None else
                                       f"{poi.estimate:.2f} [{poi.low:.2f}, {poi.high:.2f}]"))
    return result


def measure(title: str, bp: dict[Path, dict], rl: dict[Path, dict], n_boot: int, seed: int) -> dict:
    print()
    print(f"== {title}")
    steps = sorted(set().union(*[set(c) for c in (*bp.values(), *rl.values())]))
    print(f"{'step':>7s} {'feedback B/R':>13s} {'B-Pref mean (s.d.)':>22s} {'reedrl mean (s.d.)':>22s} {'B - R':>8s}")
    table = []
    for step in steps:
        a = np.array([c[step][0] for c in bp.values() if step in c])
        b = np.array([c[step][0] for c in rl.values() if step in c])
        fa = np.array([c[step][1] for c in bp.values() if step in c])
        fb = np.array([c[step][1] for c in rl.values() if step in c])

        def mean_text(x: np.ndarray) -> str:
            return f"{np.nanmean(x):.0f}" if len(x) and not np.all(np.isnan(x)) else "-"

        diff = f"{a.mean() - b.mean():+8.1f}" if len(a) and len(b) else f"{'-':>8s}"
        print(f"{step:7d} {mean_text(fa) + '/' + mean_text(fb):>13s} {summary(a) + f' [{len(a)}]':>22s} "
              f"{summary(b) + f' [{len(b)}]':>22s} {diff}")
        table.append({"step": step, "bpref": a.tolist(), "reedrl": b.tolist(),
                      "feedback_bpref": fa.tolist(), "feedback_reedrl": fb.tolist()})
    results = []
    curves = [c for c in (*bp.values(), *rl.values())]
    common = sorted(set.intersection(*[set(c) for c in curves])) if curves and all(curves) else []
    if not bp or not rl:
        print("  (one side has no curve: no contrasts)")
    elif not common:
        print("  no step common to all runs: no contrasts")
    else:
        final = common[-1]
        results.append(contrast(f"final return (step {final})", np.array([c[final][0] for c in bp.values()]),
                                np.array([c[final][0] for c in rl.values()]), n_boot, seed, (title, "final")))
        results.append(contrast(f"mean over the {len(common)} evaluations at steps {common[0]}-{common[-1]}",
                                np.array([np.mean([c[s][0] for s in common]) for c in bp.values()]),
                                np.array([np.mean([c[s][0] for s in common]) for c in rl.values()]),
                                n_boot, seed + 1, (title, "mean")))
        missing = [s for s in steps if s not in common]
        if missing:
            print(f"  (steps not in every run, left out of the contrasts: {missing})")
    return {"measure": title, "per_step": table, "contrasts": results}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--bpref", nargs="+", type=Path, required=True)
    parser.add_argument("--reedrl", nargs="+", type=Path, required=True)
    parser.add_argument("--pattern", default="prefppo-bpref-fb*-s*", help="reedrl run folders to take from a parent folder")
    parser.add_argument("--bpref-pattern", default="*", help="B-Pref run folders to take from a parent folder")
    parser.add_argument("--settings-only", action="store_true", help="only the settings check (dry runs and --print-config files)")
    parser.add_argument("--boot", type=int, default=stats.BOOTSTRAP_REPS, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0, help="seed of the difference's bootstrap")
    parser.add_argument("--json", type=Path, help="write everything to this file too")
    args = parser.parse_args()

    bpref_runs = find_dirs(args.bpref, ("run.json", "dry_run.json") if args.settings_only else ("curve.csv",), args.bpref_pattern)
    reedrl_all = find_dirs(args.reedrl, ("config.json",) if args.settings_only else ("eval.csv",), args.pattern)
    reedrl_runs = [r for r in reedrl_all if is_prefppo(r)]
    skipped = sorted(set(reedrl_all) - set(reedrl_runs))
    if not reedrl_runs:
        raise SystemExit("compare.py: no reedrl PrefPPO run or config found")
    print(f"B-Pref runs ({len(bpref_runs)}): " + ", ".join(str(r) for r in bpref_runs))
    print(f"reedrl runs ({len(reedrl_runs)}): " + ", ".join(str(r) for r in reedrl_runs)
          + (f"   (skipped, not PrefPPO: {', '.join(r.name for r in skipped)})" if skipped else ""))
    print()
    check = settings_check(bpref_runs, reedrl_runs)
    ok = print_settings(check, len(bpref_runs))
    out: dict = {"bpref_runs": [str(r) for r in bpref_runs], "reedrl_runs": [str(r) for r in reedrl_runs],
                 "settings_check": check}
    if not args.settings_only:
        bp = {r: bpref_curves(r) for r in bpref_runs}
        rl = {r: reedrl_curves(r) for r in reedrl_runs}
        out["measures"] = [
            measure("training episodes: B-Pref's own eval log (mean true return of the episodes ending at the step) "
                    "vs reedrl episodes.csv", {r: c[0] for r, c in bp.items()}, {r: c[0] for r, c in rl.items()},
                    args.boot, args.seed),
            measure("deterministic evaluation: the harness's det_eval.csv vs reedrl eval.csv",
                    {r: c[1] for r, c in bp.items() if c[1]}, {r: c[1] for r, c in rl.items()}, args.boot, args.seed + 10),
        ]
    if args.json:
        args.json.write_text(json.dumps(out, indent=2, default=str))
    if args.settings_only and not ok:
        sys.exit(1)


if __name__ == "__main__":
    main()
