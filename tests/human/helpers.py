"""Shared pieces of the human-labelling tests: a toy store, a server process, a browser."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np

from reedrl.data.segments import SegmentPairs, Segments
from reedrl.human.store import LabelStore, PostedQuery

SRC = Path(__file__).resolve().parents[2] / "src"
LENGTH = 8


def toy_pair(rng: np.random.Generator, start_1: int, start_2: int) -> tuple[SegmentPairs, np.ndarray, np.ndarray]:
    """One toy query: two segments of LENGTH steps with positions as states."""

    def segment(start: int) -> tuple[Segments, np.ndarray]:
        positions = rng.uniform(-1, 1, size=(LENGTH, 2))
        rewards = -np.linalg.norm(positions - np.array([0.5, -0.5]), axis=1)
        seg = Segments(positions[None].astype(np.float32), rng.uniform(-1, 1, (1, LENGTH, 2)).astype(np.float32),
                       rewards[None].astype(np.float32), np.array([start], np.int64))
        return seg, positions

    first, physics_1 = segment(start_1)
    second, physics_2 = segment(start_2)
    return SegmentPairs(first, second), physics_1, physics_2


def make_store(run_dir: Path, queries: int = 4, session: int = 0, needed: int = 1, seed: int = 0,
               lease_s: float = 120.0) -> LabelStore:
    """A toy run's labelling store with one session of ``queries`` queries (as a trainer posts them)."""
    store = LabelStore(run_dir / "human" / "labels.sqlite", lease_s=lease_s)
    store.set_meta(task="toy/point-reach", clip_size=32, fps=10.0, instruction="Which point gets closer to the green goal?",
                   real_fps=10.0, episode_length=50, lease_s=lease_s)
    post_session(store, session, queries, needed=needed, seed=seed)
    return store


def post_session(store: LabelStore, session: int, queries: int, needed: int = 1, seed: int = 0) -> list[int]:
    rng = np.random.default_rng(seed + 1000 * session)
    posted = []
    for index in range(queries):
        pair, p1, p2 = toy_pair(rng, 100 * session + 2 * index, 100 * session + 2 * index + 1)
        posted.append(PostedQuery(session, index, 1000 * session, pair, p1, p2, swapped=bool(index % 2)))
    return store.post(posted, needed=needed)


def start_server(run_dir: Path, port: int, token: str | None = None, host: str = "127.0.0.1") -> subprocess.Popen:
    """``python -m reedrl.human.server`` in its own process group; waits until it answers."""
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    env.pop("REEDRL_HUMAN_TOKEN", None)
    if token:
        env["REEDRL_HUMAN_TOKEN"] = token
    process = subprocess.Popen([sys.executable, "-m", "reedrl.human.server", str(run_dir), host, str(port)], env=env,
                               start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    wait_healthy(f"http://{host}:{port}", process)
    return process


def wait_healthy(url: str, process: subprocess.Popen | None = None, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process is not None and process.poll() is not None:
            out = process.stdout.read().decode() if process.stdout else ""
            raise RuntimeError(f"server exited with {process.returncode}: {out}")
        try:
            with urllib.request.urlopen(url + "/api/health", timeout=1) as response:
                if json.load(response).get("ok"):
                    return
        except OSError:
            time.sleep(0.1)
    raise TimeoutError(f"no server at {url}")


def kill(process: subprocess.Popen) -> None:
    """SIGKILL a process started in its own group, and its children."""
    if process.poll() is None:
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    process.wait(timeout=10)


def chromium_path() -> str | None:
    """Debian's Chromium (or REEDRL_CHROMIUM), None when there is none."""
    for candidate in (os.environ.get("REEDRL_CHROMIUM"), "/usr/lib/chromium/chromium", shutil.which("chromium"),
                      shutil.which("chromium-browser")):
        if candidate and Path(candidate).is_file():
            return candidate
    return None


# A short PEBBLE run on a real DMC task: two sessions of four queries of 10-step segments.
HUMAN_TINY = [
    "--algo", "pebble", "--steps", "500", "--no-progress", "--sampler", "uniform",
    "--set", "episode_length=100",
    "--set", "eval_every=500",
    "--set", "eval_episodes=1",
    "--set", "checkpoint_every=100",
    "--set", "sac.hidden_units=32",
    "--set", "sac.batch_size=32",
    "--set", "pebble.num_seed_steps=100",
    "--set", "pebble.num_unsup_steps=100",
    "--set", "pebble.feedback=8",
    "--set", "pebble.queries_per_session=4",
    "--set", "pebble.session_every=200",
    "--set", "pebble.segment_length=10",
    "--set", "pebble.reset_updates=5",
    "--set", "pebble.reward_probe_size=0",
    "--set", "reward.max_epochs=5",
    "--set", "threads=1",
    "--set", "human.clip_size=64",
    "--set", "human.fps=20",
]


def oracle_choice(store: LabelStore, query_id: int, window: int = 0) -> str:
    """What the oracle teacher answers, as an on-screen choice (the test reads the true
    rewards from the store; the page never shows them). ``window``: SURF's stored steps on each
    side, which the oracle does not judge (nor is shown)."""
    arrays = store.arrays(query_id)
    swapped = bool(store.query_row(query_id)["swapped"])
    centre = slice(window, arrays["true_rewards_1"].shape[-1] - window)
    r1, r2 = (float(arrays[f"true_rewards_{i}"][..., centre].astype(np.float64).sum()) for i in (1, 2))
    if r1 == r2:
        return "equal"
    first_wins = r1 > r2
    return "left" if first_wins != swapped else "right"


def start_train(out: Path, name: str, *args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.Popen([sys.executable, "-m", "reedrl", "train", *args, "--out", str(out), "--name", name],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_for_store(run_dir: Path, queries: int, process: subprocess.Popen | None = None, timeout: float = 180.0) -> LabelStore:
    """The run's store once it holds ``queries`` queries."""
    path = run_dir / "human" / "labels.sqlite"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process is not None and process.poll() is not None:
            raise RuntimeError(f"trainer exited with {process.returncode}: {process.stderr.read()[-3000:] if process.stderr else ''}")
        if path.is_file():
            store = LabelStore(path)
            if len(store._read("SELECT id FROM query")) >= queries:
                return store
            store.close()
        time.sleep(0.2)
    raise TimeoutError(f"{path} never held {queries} queries")


def label_over_http(port: int, store: LabelStore, count: int, process: subprocess.Popen, labeller: str = "script",
                    window: int = 0) -> list[int]:
    """Answer ``count`` queries through the API as the oracle would (no browser)."""

    def post(path: str, body: dict) -> dict:
        request = urllib.request.Request(f"http://127.0.0.1:{port}{path}", data=json.dumps(body).encode(),
                                         headers={"Content-Type": "application/json", "X-Reedrl": "1"})
        with urllib.request.urlopen(request, timeout=60) as response:
            return json.load(response)

    answered: list[int] = []
    deadline = time.monotonic() + 300
    while len(answered) < count and time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"trainer exited with {process.returncode}: {process.stderr.read()[-3000:] if process.stderr else ''}")
        query = post("/api/next", {"labeller": labeller})["query"]
        if query is None:
            time.sleep(0.2)
            continue
        post("/api/answer", {"query_id": query["id"], "labeller": labeller, "choice": oracle_choice(store, query["id"], window),
                             "client_id": f"http-{labeller}-{query['id']}"})
        answered.append(query["id"])
    return answered


def label_beside_an_oracle_run(out: Path, args: list[str], queries_per_session: int, total: int, window: int = 0) -> LabelStore:
    """Train ``args`` twice, with the oracle and with the human teacher answered over HTTP as
    the oracle would; both must end cleanly. Returns the human run's store."""
    from reedrl.human.server import free_port

    port = free_port()
    oracle = start_train(out, "oracle", *args, "--teacher", "oracle")
    human = start_train(out, "human", *args, "--teacher", "human", "--set", f"human.port={port}")
    try:
        store = wait_for_store(out / "human", queries_per_session, human)
        wait_healthy(f"http://127.0.0.1:{port}")
        assert len(label_over_http(port, store, total, human, window=window)) == total
        for process in (human, oracle):
            _, err = process.communicate(timeout=300)
            assert process.returncode == 0, err[-3000:]
    finally:
        for process in (human, oracle):
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
    return store


def start_label(run_dir: Path, port: int, *args: str, lines: int = 1) -> tuple[subprocess.Popen, list[str]]:
    """``reedrl label RUN --port PORT ARGS`` and the ``lines`` it prints first (URL, invitations)."""
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    process = subprocess.Popen([sys.executable, "-m", "reedrl", "label", str(run_dir), "--port", str(port), *args], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_healthy(f"http://127.0.0.1:{port}", process)
    return process, [process.stdout.readline().strip() for _ in range(lines)]
