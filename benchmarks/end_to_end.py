"""Whole-loop throughput of PEBBLE and PEBBLE+REED: env steps/s per phase and where time goes.

Not a test: ``python benchmarks/end_to_end.py`` (``--quick`` for shorter windows). For each
setting (``cpu-mini``: benchmarks/protocols/cpu-mini.yaml; ``paper``: the walker-walk paper
preset) and method it runs the real loop on walker-walk for a short window of each phase --
seed steps, unsupervised exploration, three feedback sessions (REED epoch, query selection,
reward training, relabel) and joint training between them -- and measures

- env steps/s of each phase (from the loop's own step events);
- the seconds of each part of a session (the loop's ``time/*`` session metrics);
- a projection of a full run of that setting: the phase rates times the protocol's step counts,
  and the session parts that scale with the buffer (REED epochs, relabel) scaled from the
  measured buffer to the buffer each of the protocol's sessions sees. The projection is labelled
  as such; the windows are measured.

Writes ``benchmarks/results/end_to_end.json`` with the machine description;
``benchmarks/throughput.py`` records the same figures (section ``end_to_end``) beside the
hot-path figures.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from reedrl.algorithms.pebble import LoopState, PebbleLoop
from reedrl.runs.presets import resolve_config
from reedrl.runs.train import build_components, new_run

PROTOCOL = Path(__file__).parent / "protocols" / "cpu-mini.yaml"
TASK = "walker-walk"
SESSIONS = 3
SCALED_PARTS = ("time/hooks_before_s", "time/relabel_s")
"""Session parts linear in the buffer size (REED trains on all of it; relabel covers all of it)."""


def settings() -> dict[str, dict[str, Any]]:
    """Overrides of each measured setting, with the feedback amount of its headline run."""
    spec = yaml.safe_load(PROTOCOL.read_text())
    cpu_mini = {k: v for k, v in spec["base"].items() if not k.startswith(("eval", "checkpoint"))}
    return {
        "cpu-mini": {**cpu_mini, "pebble.feedback": 50},
        "paper": {"pebble.feedback": 500, "threads": None},  # Paper T3/T4/T5/T6 walker-walk
    }


def window_config(overrides: dict[str, Any], method: str, window: int):
    """The setting's config with a short schedule: 1000 seed steps, then ``window`` steps of
    unsupervised exploration and of joint training after each of :data:`SESSIONS` sessions."""
    full = resolve_config(TASK, algo="pebble", overrides=overrides, aux=method)
    pebble = full.pebble
    steps = pebble.num_seed_steps + window * (SESSIONS + 1)
    short = {
        **overrides,
        "steps": steps,
        "eval_every": steps,
        "eval_episodes": 1,
        "checkpoint_every": 10 * steps,
        "pebble.num_unsup_steps": window,
        "pebble.session_every": window,
        "pebble.feedback": pebble.queries_per_session * SESSIONS,
        "pebble.queries_per_session": pebble.queries_per_session,
    }
    return full, resolve_config(TASK, algo="pebble", overrides=short, aux=method)


def measure(overrides: dict[str, Any], method: str, window: int) -> dict[str, Any]:
    full, config = window_config(overrides, method, window)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = new_run(config, Path(tmp))
        parts = build_components(config, run_dir, resume=False)
        stamps: list[tuple[int, float]] = []
        sessions: list[dict[str, float]] = []

        def on_event(event: str, state: LoopState, data: dict[str, Any]) -> None:
            if event == "step":
                stamps.append((state.step, time.perf_counter()))
            elif event == "session":
                sessions.append({"buffer": float(len(parts.buffer)), **{k: float(v) for k, v in data.items() if k.startswith("time/")}})

        PebbleLoop(parts, LoopState(), on_event).run()
    steps = np.array([s for s, _ in stamps])
    times = np.array([t for _, t in stamps])
    gaps = np.diff(times)
    step_of_gap = steps[1:]  # the gap before this step was spent producing it
    pebble = config.pebble
    session_steps = {pebble.first_session_step + i * window + 1 for i in range(SESSIONS)}
    plain = np.array([s not in session_steps for s in step_of_gap])

    def rate(lo: int, hi: int) -> float:
        sel = plain & (step_of_gap > lo) & (step_of_gap <= hi)
        return float(sel.sum() / gaps[sel].sum())

    phases = {
        "seed_steps_per_s": rate(1, pebble.num_seed_steps),
        "unsup_steps_per_s": rate(pebble.num_seed_steps, pebble.first_session_step),
        "joint_steps_per_s": rate(pebble.first_session_step + 1, config.steps),
    }
    return {"window": window, "measured": {**phases, "sessions": sessions}, "projected": project(full, phases, sessions)}


def project(full, phases: dict[str, float], sessions: list[dict[str, float]]) -> dict[str, Any]:
    """Seconds of a full run of ``full``'s schedule from the measured rates and sessions."""
    pebble = full.pebble
    count = int(np.ceil(pebble.feedback / pebble.queries_per_session))
    at = [pebble.first_session_step + i * pebble.session_every for i in range(count)]
    at = [s for s in at if s < full.steps]
    last = sessions[-1]  # the largest measured buffer: least dominated by fixed costs
    per_transition = sum(last[k] for k in SCALED_PARTS) / last["buffer"]
    fixed = last["time/session_s"] - sum(last[k] for k in SCALED_PARTS)
    seconds = {
        "seed": pebble.num_seed_steps / phases["seed_steps_per_s"],
        "unsupervised": pebble.num_unsup_steps / phases["unsup_steps_per_s"],
        "joint": (full.steps - pebble.first_session_step) / phases["joint_steps_per_s"],
        "sessions": sum(fixed + per_transition * min(step, full.capacity) for step in at),
    }
    total = sum(seconds.values())
    return {
        "steps": full.steps,
        "sessions": len(at),
        "seconds": seconds,
        "share": {k: v / total for k, v in seconds.items()},
        "total_hours": total / 3600,
        "env_steps_per_s": full.steps / total,
    }


def measure_all(quick: bool = False, which: list[str] | None = None) -> dict[str, dict[str, Any]]:
    """Every (setting, method) figure; prints a summary line of each."""
    default_threads = torch.get_num_threads()
    windows = {"cpu-mini": 500 if quick else 1000, "paper": 100 if quick else 200}
    figures: dict[str, dict[str, Any]] = {}
    for setting in which or ["cpu-mini", "paper"]:
        overrides = settings()[setting]
        for method in ("none", "reed-contrastive"):
            name = f"{setting}/{'pebble' if method == 'none' else 'pebble+' + method}"
            torch.set_num_threads(default_threads)  # a setting's ``threads`` applies to its runs only
            result = measure(overrides, method, windows[setting])
            figures[name] = result
            m, p = result["measured"], result["projected"]
            session = m["sessions"][-1]
            print(
                f"{name:32s} steps/s: seed {m['seed_steps_per_s']:.0f}, unsup {m['unsup_steps_per_s']:.1f}, "
                f"joint {m['joint_steps_per_s']:.1f}; session at {session['buffer']:.0f} transitions "
                f"{session['time/session_s']:.2f} s (REED {session['time/hooks_before_s']:.2f}, relabel "
                f"{session['time/relabel_s']:.3f}, reward {session['time/reward_train_s']:.2f})"
            )
            share = ", ".join(f"{k} {100 * v:.0f}%" for k, v in p["share"].items())
            print(f"{'':32s} projected full run: {p['total_hours']:.2f} h, {p['env_steps_per_s']:.1f} steps/s; {share}")
    torch.set_num_threads(default_threads)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter windows (noisier)")
    parser.add_argument("--setting", choices=["cpu-mini", "paper"], action="append", help="default: both")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "end_to_end.json"))
    args = parser.parse_args()
    from throughput import machine  # benchmarks/ is the script's folder

    figures = measure_all(args.quick, args.setting)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"machine": machine(), "figures": figures, "quick": args.quick, "date": time.strftime("%Y-%m-%d %H:%M:%S")}, indent=2))
    print(f"written: {out}")


if __name__ == "__main__":
    main()
