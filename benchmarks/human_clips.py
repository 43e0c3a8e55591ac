"""How long a labeller waits for the next clips: a 10-query walker session labelled in Chromium.

Not a test: ``python benchmarks/human_clips.py`` (``--answer-every 2 --queries 10``). It does
what a labelling study does, on the real pieces:

1. a labelling server process (``python -m reedrl.human.server``) on a DMC walker-walk run's
   store, the default clip settings (256 px, 25 fps, 50-step segments, as the walker preset's
   segment length), its render processes started;
2. the trainer posts one session of ``--queries`` queries (segments of a random-action walker,
   their simulator states stored as the trainer stores them);
3. Debian's Chromium opens the page; from the moment the first query's clips play, the labeller
   answers one query every ``--answer-every`` seconds (a key press);
4. after each answer it measures, in the page, the time until the next query's two clips are
   both playing (``readyState >= 3``, not paused, ``currentTime`` advancing).

Writes ``benchmarks/results/human_clip_latency.json`` (median and max wait, each wait, the render
seconds per clip from the server's log of its pool, the machine). ``tests/human/test_browser_latency.py``
runs the same measurement in CI and requires median and max under 0.5 s.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "human_clip_latency.json"
TASK = "dmc/walker-walk"
SEGMENT = 50  # the walker preset's pebble.segment_length

PLAYING = """(id) => ['left', 'right'].every(side => {
  const v = document.getElementById(side);
  return window.reedrl.query && window.reedrl.query.id === id && v.readyState >= 3 && !v.paused && v.currentTime > 0;
})"""


def post_walker_session(store: Any, queries: int, seed: int = 0) -> list[int]:
    """One session of ``queries`` walker queries, posted as the human teacher posts them."""
    from reedrl.data.segments import SegmentPairs, Segments
    from reedrl.envs import make_env
    from reedrl.human.clips import state_capture
    from reedrl.human.store import PostedQuery

    env = make_env(TASK, seed=seed)
    env.reset(seed=seed)
    capture, rng = state_capture(TASK), np.random.default_rng(seed)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]

    def segment(start: int) -> tuple[Segments, np.ndarray]:
        states, obs, actions = [], [], []
        for _ in range(SEGMENT):
            action = rng.uniform(-1, 1, act_dim).astype(np.float32)
            observation, *_ = env.step(action)
            states.append(capture(env))
            obs.append(observation)
            actions.append(action)
        seg = Segments(np.asarray(obs, np.float32)[None].reshape(1, SEGMENT, obs_dim), np.asarray(actions)[None],
                       np.zeros((1, SEGMENT), np.float32), np.array([start], np.int64))
        return seg, np.asarray(states)

    posted = []
    for index in range(queries):
        (first, physics_1), (second, physics_2) = segment(2 * index * SEGMENT), segment((2 * index + 1) * SEGMENT)
        posted.append(PostedQuery(0, index, 1000, SegmentPairs(first, second), physics_1, physics_2, swapped=bool(index % 2)))
    return store.post(posted)


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _wait_healthy(port: int, process: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"the labelling server exited with {process.returncode}")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=1):
                return
        except OSError:
            time.sleep(0.1)
    raise TimeoutError("the labelling server did not answer")


def measure(browser: Any, work: Path, queries: int = 10, answer_every: float = 2.0, warm_s: float = 120.0,
            screenshot: Path | None = None) -> dict[str, Any]:
    """Run the scenario of the module docstring with a Playwright ``browser``; the figures.
    ``screenshot``: a picture of the page, mid-loop, at the fourth query (the docs' picture)."""
    from reedrl.human.store import LabelStore
    from reedrl.human.teacher import default_instruction

    store = LabelStore(work / "human" / "labels.sqlite")
    # As open_run_store writes it for a wait-mode walker run (the trainer is idle while it waits).
    store.set_meta(task=TASK, env_seed=0, clip_size=256, fps=25.0, real_fps=40.0, episode_length=1000, env_kwargs={}, clip_quality="fast",
                   instruction=default_instruction(TASK), lease_s=120.0, mode="wait", trainer_status="waiting")
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    server = subprocess.Popen([sys.executable, "-m", "reedrl.human.server", str(work), "127.0.0.1", str(port)], env=env,
                              start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = None
    try:
        _wait_healthy(port, server)
        context = browser.new_context(viewport={"width": 1100, "height": 640})
        page = context.new_page()
        page.goto(f"http://127.0.0.1:{port}/?labeller=alice")
        # A trainer starts its server long before the first session: its render processes are up.
        deadline = time.monotonic() + warm_s
        while not json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=5))["clips_ready"]:
            if time.monotonic() > deadline:
                raise TimeoutError(f"the render processes did not start within {warm_s} s")
            time.sleep(0.2)
        posted_at = time.monotonic()
        ids = post_walker_session(store, queries)
        page.wait_for_function(PLAYING, arg=ids[0], timeout=120_000, polling="raf")
        first_s = time.monotonic() - posted_at
        waits_ms, advancing = [], []
        for number in range(len(ids)):
            if screenshot is not None and number == 3:
                page.wait_for_timeout(answer_every * 500)
                page.screenshot(path=str(screenshot), full_page=True)
                page.wait_for_timeout(answer_every * 500)
            else:
                page.wait_for_timeout(answer_every * 1000)
            pressed = page.evaluate("performance.now()")
            page.keyboard.press("1" if number % 2 else "2")
            if number + 1 == len(ids):
                break
            playing = page.wait_for_function(f"(id) => ({PLAYING})(id) && performance.now()", arg=ids[number + 1],
                                             timeout=120_000, polling="raf").json_value()
            waits_ms.append(float(playing) - float(pressed))
            before = page.evaluate("['left','right'].map(id => document.getElementById(id).currentTime)")
            page.wait_for_timeout(150)
            after = page.evaluate("['left','right'].map(id => document.getElementById(id).currentTime)")
            advancing.append(all(b != a for b, a in zip(before, after, strict=True)))
        page.wait_for_function(f"() => window.reedrl.answered === {len(ids)}", timeout=60_000)
        answers = store.answers()
    finally:
        if context is not None:
            context.close()
        if server.poll() is None:
            os.killpg(server.pid, signal.SIGKILL)
        server.wait(timeout=10)
    return {
        "task": TASK, "queries": queries, "answer_every_s": answer_every, "clip_size": 256, "fps": 25.0, "segment_length": SEGMENT,
        "first_query_playing_after_post_s": round(first_s, 3),
        "wait_after_answer_ms": [round(w, 1) for w in waits_ms],
        "median_wait_ms": round(statistics.median(waits_ms), 1), "max_wait_ms": round(max(waits_ms), 1),
        "currentTime_advancing": advancing,
        "stored_answer_ms": [a["ms"] for a in answers],
        "stored_wait_ms": [a.get("wait_ms") for a in answers],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--queries", type=int, default=10)
    parser.add_argument("--answer-every", type=float, default=2.0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--screenshot", type=Path, default=None, help="also save a picture of the page (docs/human-labelling.png)")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    from reedrl.utils.machine import describe_machine

    sys.path.insert(0, str(ROOT))
    from tests.human.helpers import chromium_path

    with sync_playwright() as playwright, tempfile.TemporaryDirectory() as work:
        browser = playwright.chromium.launch(executable_path=chromium_path(), headless=True,
                                             args=["--autoplay-policy=no-user-gesture-required", "--mute-audio"])
        result = measure(browser, Path(work), args.queries, args.answer_every, screenshot=args.screenshot)
        browser.close()
    result["machine"] = describe_machine()
    print(json.dumps({k: v for k, v in result.items() if k != "machine"}, indent=1))
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
