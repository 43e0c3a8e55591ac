"""The ``human`` teacher: a person labels each session's queries in the browser.

It plugs into the one feedback session (:class:`reedrl.algorithms.session.FeedbackSession`)
as a :class:`~reedrl.teachers.base.QueryTeacher`. At each session it

1. posts the M queries, with each segment's simulator states for its clips, to the labelling
   store (``RUN/human/labels.sqlite``); a query's key is (session, index, start indices), so a
   resumed trainer that selects the same queries again finds the answers given before the
   crash and only the unanswered ones are asked;
2. ``human.mode=wait``: waits until they are answered (or ``human.max_wait``), logging the URL
   and progress every ``human.progress_every`` s and restarting the server if it died;
   ``human.mode=async``: goes on at once (except at the first session: there is no reward to
   train on before the first labels, so it waits as rl-teacher does);
3. returns every answered query the durable preference log lacks, this session's and any
   earlier one's answered late, and closes them (no more undo). The log is the truth for
   "already returned", so a crash between the store and the log neither loses nor
   duplicates a label.

With ``human.gold_per_session=k`` each session also posts k gold queries (:func:`gold_pairs`):
pairs from the replay buffer whose true returns differ clearly, served mixed in among the
session's queries. The session waits for them like the others, but they are never returned
(never trained on, never in the preference log): their answers only score the labellers
(:meth:`~reedrl.human.store.LabelStore.labeller_stats`).

The trainer runs the labelling server as a child process (``python -m
reedrl.human.server``) in its own session; it ends when the trainer ends, also on SIGKILL
(it watches its parent), and a resumed trainer starts it again on the same port.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from reedrl.data.segments import SegmentPairs, Segments
from reedrl.errors import ConfigError
from reedrl.human.clips import clip_workers, ffmpeg_exe, state_capture
from reedrl.human.config import HumanConfig, is_loopback
from reedrl.human.server import (
    PUBLIC_URL_ENV,
    TOKEN_ENV,
    ServerError,
    check_port,
    free_port,
    public_url,
    require_extra,
)
from reedrl.human.store import LabelStore, PostedQuery
from reedrl.teachers.base import QueryContext
from reedrl.utils.rng import derive_seed

Log = Callable[[str], None]


def _stderr(message: str) -> None:
    print(f"reedrl: {message}", file=sys.stderr, flush=True)


_WHOLE_CLIP = "Judge the whole clip; if both are equally good or bad, answer equal."
INSTRUCTIONS: dict[str, str] = {
    # Written from each task's reward (dm_control's suite files, Meta-World's v3 reward functions),
    # so that a person judges what the oracle teacher's return measures.
    "dmc/walker-walk": "Which walker walks better? Its torso should stay upright and high (not fallen, not "
                       "crouching) while it moves to the right at a steady walk, about 1 m/s: faster earns no more.",
    "dmc/cheetah-run": "Which cheetah runs to the right faster? Only forward speed counts (up to 10 m/s): "
                       "how it looks, even flipping over, does not, and moving backwards earns nothing.",
    "dmc/quadruped-walk": "Which quadruped walks better? Its body should stay upright, not tipped over, while it "
                          "moves forward at a walk, about 0.5 m/s.",
    "metaworld/button-press-v3": "Which arm presses the button better? Reaching the button comes first; pushing it "
                                 "all the way into its box is the goal.",
    "metaworld/sweep-into-v3": "Which arm sweeps the puck into the hole better? Reaching the puck comes first, "
                               "then pushing it along the table towards the hole; in the hole is the goal.",
    "metaworld/drawer-open-v3": "Which arm opens the drawer better? Reaching the handle comes first; pulling the "
                                "drawer out, the further the better, is the goal.",
    "metaworld/drawer-close-v3": "Which arm closes the drawer better? Reaching the open drawer comes first; pushing "
                                 "it shut is the goal.",
    "metaworld/window-open-v3": "Which arm opens the window better? Reaching the window's handle comes first; "
                                "sliding the window open, the further the better, is the goal.",
    "metaworld/door-open-v3": "Which arm opens the door better? Reaching the handle comes first; swinging the door "
                              "open, the wider the better, is the goal.",
}
"""The labelling page's instruction per preset task (``human.instruction`` overrides it)."""
_LOCOMOTION = {"HalfCheetah": "run", "Hopper": "hop", "Walker2d": "walk", "Ant": "walk", "Humanoid": "walk"}


def default_instruction(task: str) -> str:
    """What the labelling page asks for ``task``: :data:`INSTRUCTIONS`, gymnasium's MuJoCo
    locomotion tasks from their reward (forward speed while healthy), else a generic question."""
    if task in INSTRUCTIONS:
        return f"{INSTRUCTIONS[task]} {_WHOLE_CLIP}"
    short = task.split("/", 1)[-1]
    body = short.split("-v", 1)[0]
    if task.startswith("gym/") and body in _LOCOMOTION:
        return (f"Which {body} moves to the right faster? Forward speed is what counts; falling over or stalling "
                f"earns little. {_WHOLE_CLIP}")
    return f"Task {short}: which of the two clips does it better? {_WHOLE_CLIP}"


def real_fps(task: str, env: Any) -> float | None:
    """Simulator steps per second of real time (DMC: 1 / control timestep), for the page."""
    if task.startswith("dmc/"):
        return 1.0 / float(env.unwrapped.dmc_env.control_timestep())
    if not task.startswith(("dmc/", "toy/")) and getattr(env.unwrapped, "dt", None):
        return 1.0 / float(env.unwrapped.dt)  # MuJoCo envs (Meta-World, gymnasium's): timestep x frame skip
    return None


def open_run_store(run_dir: Path, config: HumanConfig, task: str, seed: int, episode_length: int | None,
                   fps_real: float | None, env_kwargs: dict[str, Any] | None = None, threads: int | None = 1) -> LabelStore:
    """The run's labelling store (``RUN/human/labels.sqlite``) with what its server needs to
    render and explain the clips: the task, the env seed (MetaWorld's objects and goal), the
    clip settings and the instruction."""
    store = LabelStore(Path(run_dir) / "human" / "labels.sqlite", lease_s=config.lease_s)
    store.set_meta(
        task=task, env_seed=derive_seed(seed, "env"), clip_size=config.clip_size, fps=config.fps, real_fps=fps_real,
        episode_length=episode_length, env_kwargs=dict(env_kwargs or {}),
        instruction=config.instruction or default_instruction(task), lease_s=config.lease_s, mode=config.mode,
        render_workers=clip_workers(config.render_workers, threads, trainer_idle=config.mode == "wait"),
        clip_quality=config.clip_quality, trainer_status="training",
    )
    return store


def shown_swapped(seed: int, session: int, index: int) -> bool:
    """Whether query ``index`` of ``session`` shows its first segment on the right (recorded)."""
    return bool(derive_seed(seed, "human-swap", session, index) % 2)


GOLD_CANDIDATES = 20
"""Random pairs drawn per gold query wanted: the k of the ``20 k`` with the largest true-return
gap become the session's gold queries."""


def gold_pairs(buffer: Any, count: int, length: int, rng: np.random.Generator, window: int = 0,
               exclude: set[tuple[int, int]] | None = None) -> tuple[SegmentPairs, np.ndarray]:
    """``count`` gold pairs of ``length``-step segments from ``buffer`` and their true labels.

    Draws ``GOLD_CANDIDATES * count`` uniform pairs (as the query candidates are drawn:
    :meth:`~reedrl.data.replay.ReplayBuffer.sample_segments`, the recent episodes) and keeps
    the ``count`` with the largest absolute difference of true return, which must be > 0, over
    the centre ``length - 2 window`` steps the person is shown (SURF's stored window aside). A
    pair's label is 1.0 when its first segment has the higher return, else 0.0. A candidate
    whose start indices, in either order, are in ``exclude`` (queries asked already) is passed
    over. Fewer pairs come back only when fewer candidates qualify.
    """
    draws = GOLD_CANDIDATES * count
    segments = buffer.sample_segments(2 * draws, length, rng)
    candidates = SegmentPairs(segments.subset(np.arange(draws)), segments.subset(np.arange(draws, 2 * draws)))
    centre = slice(window, length - window)
    gap = (candidates.first.true_rewards[:, centre].astype(np.float64).sum(1)
           - candidates.second.true_rewards[:, centre].astype(np.float64).sum(1))
    chosen: list[int] = []
    seen = set(exclude or ())
    for i in np.argsort(-np.abs(gap), kind="stable"):
        starts = (int(candidates.first.start_indices[i]), int(candidates.second.start_indices[i]))
        if len(chosen) == count or gap[i] == 0:
            break
        if starts not in seen and starts[::-1] not in seen:  # a pair drawn twice is one gold query
            seen.add(starts)
            chosen.append(int(i))
    index = np.array(chosen, dtype=np.int64)
    return candidates.subset(index), (gap[index] > 0).astype(np.float64)


def check_states(task: str, algo: str, vector_env: str, what: str) -> None:
    """Fail before a run is written when ``what`` (a setting) needs simulator states this run
    cannot keep: a task without clips, or PrefPPO's envs in other processes."""
    state_capture(task)
    if algo == "prefppo" and vector_env != "sync":
        raise ConfigError(f"{what} with --algo prefppo needs prefppo.vector_env=sync "
                          "(the simulator states for clips are read from the envs in this process)")


def check_human(task: str, algo: str, config: HumanConfig, vector_env: str = "sync") -> None:
    """Fail before a run is written: the extra, ffmpeg, a renderable task, the loop, the port."""
    require_extra()
    ffmpeg_exe()
    check_states(task, algo, vector_env, "pebble.teacher=human")
    if config.port:
        check_port(config.host, config.port)


class HumanTeacher:
    """Labels queries by asking people in the browser (see the module docstring)."""

    name = "human"
    costly = True  # each label costs a person's time: never relabelled on resume
    asks_person = True  # the session hands a person the queries (label_queries), not their rewards

    def __init__(
        self,
        config: HumanConfig,
        run_dir: Path,
        task: str,
        segment_length: int,
        seed: int,
        episode_length: int | None = None,
        fps_real: float | None = None,
        log: Log = _stderr,
        start_server: bool = True,
        env_kwargs: dict[str, Any] | None = None,
        threads: int | None = 1,
    ) -> None:
        require_extra()
        ffmpeg_exe()
        self.config, self.run_dir, self.task = config, Path(run_dir), task
        self.segment_length, self.seed, self.log = segment_length, seed, log
        self.store = open_run_store(self.run_dir, config, task, seed, episode_length, fps_real, env_kwargs, threads)
        self.token = config.token or (None if is_loopback(config.host) else run_token(self.run_dir / "human" / "token"))
        self.port = config.port or free_port(config.host)
        self._server: subprocess.Popen | None = None
        self._announced = False
        self._serves = start_server
        if start_server:
            self._ensure_server()

    @classmethod
    def for_run(cls, config: Any, run_dir: Path, log: Log = _stderr) -> HumanTeacher:
        """The teacher of a run (``config``: its :class:`~reedrl.runs.config.RunConfig`)."""
        from reedrl.envs import make_env

        env = make_env(config.task, seed=0, episode_length=config.episode_length, env_kwargs=config.env_kwargs)
        return cls(config.human, run_dir, config.task, config.pebble.segment_length, config.seed,
                   episode_length=config.episode_length, fps_real=real_fps(config.task, env), log=log,
                   env_kwargs=config.env_kwargs, threads=config.threads)

    # ------------------------------------------------------------------ the Teacher protocol
    def label(self, rewards_1: np.ndarray, rewards_2: np.ndarray) -> np.ndarray:
        raise TypeError("the human teacher labels queries (label_queries), not reward arrays")

    def update_reference(self, mean_episode_return: float) -> None:
        """People need no return threshold."""

    def state_dict(self) -> dict[str, Any]:
        return {"teacher": "human"}  # the answers are in the store, not in checkpoints

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass

    # ------------------------------------------------------------------ the QueryTeacher protocol
    def label_queries(self, queries: SegmentPairs, context: QueryContext) -> tuple[SegmentPairs, np.ndarray]:
        self._ensure_server()  # started again if it died since the last session
        # SURF stores l + 2w steps and labels the centre l: the person judges that centre only.
        window = context.window
        length = queries.first.length - 2 * window
        physics_1 = context.buffer.segment_sim_states(queries.first.start_indices + window, length)
        physics_2 = context.buffer.segment_sim_states(queries.second.start_indices + window, length)
        posted = [
            PostedQuery(
                context.session, index, context.step, queries.subset(np.array([index])), physics_1[index], physics_2[index],
                swapped=shown_swapped(self.seed, context.session, index),
            )
            for index in range(len(queries))
        ]
        if self.config.gold_per_session and len(queries):
            posted += self._gold(context, queries)
            # Posted in the order they are served, so that the query ids (which the page sees)
            # interleave too and do not tell the gold ones apart.
            posted.sort(key=lambda query: (query.index if query.rank is None else query.rank, query.gold))
        ids = self.store.post(posted, needed=self.config.redundancy)
        if self.config.mode == "wait" or context.session == 0:
            self._wait(ids, context.session)
        return self._collect(queries, context)

    def close(self) -> None:
        """Stop the labelling server (the store stays on disk)."""
        self.store.set_meta(trainer_status="finished")
        if self._server is not None and self._server.poll() is None:
            self._server.terminate()
            try:
                self._server.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._server.kill()
        self._server = None

    # ------------------------------------------------------------------ pieces
    @property
    def url(self) -> str:
        """What labellers open: ``human.public_url``, else this machine's name for a wildcard host."""
        return public_url(self.config.host, self.port, self.config.public_url or None)

    @property
    def _health_url(self) -> str:
        host = self.config.host
        local = is_loopback(host) or host in ("0.0.0.0", "::")
        host = f"[{host}]" if ":" in host else host
        return f"http://127.0.0.1:{self.port}/api/health" if local else f"http://{host}:{self.port}/api/health"

    def _wait(self, ids: list[int], session: int) -> None:
        self.store.set_meta(trainer_status="waiting")
        started = last_log = time.monotonic()
        done = len(self.store.done(ids))  # a resumed session may have answers already
        if done < len(ids):
            self.log(f"session {session}: waiting for {len(ids) - done} labels at {self.url} ({done}/{len(ids)})")
        while True:
            done = len(self.store.done(ids))
            if done == len(ids):
                break
            now = time.monotonic()
            if self.config.max_wait and now - started >= self.config.max_wait:
                self.log(f"session {session}: {done}/{len(ids)} labelled after human.max_wait={self.config.max_wait:g} s; "
                         "going on, the rest stay posted")
                break
            if now - last_log >= self.config.progress_every:
                last_log = now
                self.log(f"session {session}: waiting for {len(ids) - done} labels at {self.url} ({done}/{len(ids)})")
            self._ensure_server()
            time.sleep(0.25)
        self.store.set_meta(trainer_status="training")

    def _gold(self, context: QueryContext, queries: SegmentPairs) -> list[PostedQuery]:
        """The session's gold queries, indices ``size`` .. ``size + k - 1`` (distinct keys), each
        ranked uniformly among the session's ``size`` queries. Their own generator, seeded by
        the run's seed and the session: the loop's random streams are untouched, and a resumed
        session draws the same pairs from the same buffer, so their keys find the answers
        given before the crash."""
        size, length = len(queries), queries.first.length
        rng = np.random.default_rng(derive_seed(self.seed, "human-gold", context.session))
        window = context.window
        # Never a pair asked before (the person would see it twice; a real one's label is
        # trained on): the earlier sessions' queries and this session's. Not this session's gold
        # queries, which a resumed session finds in the store and must draw again.
        asked = self.store.start_pairs(before_session=context.session)
        asked |= set(zip(queries.first.start_indices.tolist(), queries.second.start_indices.tolist(), strict=True))
        pairs, labels = gold_pairs(context.buffer, self.config.gold_per_session, length, rng, window, exclude=asked)
        ranks = rng.uniform(0.0, size, size=len(labels))
        physics_1 = context.buffer.segment_sim_states(pairs.first.start_indices + window, length - 2 * window)
        physics_2 = context.buffer.segment_sim_states(pairs.second.start_indices + window, length - 2 * window)
        return [
            PostedQuery(
                context.session, size + j, context.step, pairs.subset(np.array([j])), physics_1[j], physics_2[j],
                swapped=shown_swapped(self.seed, context.session, size + j), gold=True, gold_label=float(labels[j]),
                rank=float(ranks[j]),
            )
            for j in range(len(labels))
        ]

    def _collect(self, queries: SegmentPairs, context: QueryContext) -> tuple[SegmentPairs, np.ndarray]:
        logged = {tuple(pair) for pair in context.preferences.start_index_pairs().tolist()}
        fresh, gold = [], []
        for query_id in self.store.answered():
            row = self.store.query_row(query_id)
            if row["gold"]:
                if not row["closed"]:
                    gold.append(query_id)  # closed like the others (no more undo), never trained on
            elif (row["start_1"], row["start_2"]) not in logged:
                fresh.append(query_id)
        pairs = [self.store.pair(query_id)[0] for query_id in fresh]
        labels = np.array([self.store.label(query_id) for query_id in fresh], dtype=np.float64)
        self.store.close_queries(fresh + gold)
        if not pairs:
            return queries.subset(np.arange(0)), labels
        return SegmentPairs(_concat([p.first for p in pairs]), _concat([p.second for p in pairs])), labels

    def _ensure_server(self) -> None:
        """Start the labelling server (again, when it died)."""
        if not self._serves:
            return
        if self._server is not None and self._server.poll() is None:
            return
        if self._server is not None:
            self.log(f"the labelling server exited ({self._server.returncode}); starting it again")
        deadline = time.monotonic() + 10  # a killed trainer's server notices within 0.5 s and exits
        while True:
            try:
                check_port(self.config.host, self.port)
                break
            except ServerError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.25)
        env = dict(os.environ)
        env.pop(TOKEN_ENV, None)
        env.pop(PUBLIC_URL_ENV, None)
        if self.token:
            env[TOKEN_ENV] = self.token
        if self.config.public_url:
            env[PUBLIC_URL_ENV] = self.config.public_url
        env.setdefault("MUJOCO_GL", "egl")
        log_path = self.run_dir / "human" / "server.log"
        with open(log_path, "ab") as server_log:
            self._server = subprocess.Popen(
                [sys.executable, "-m", "reedrl.human.server", str(self.run_dir), self.config.host, str(self.port), str(os.getpid())],
                env=env, stdout=server_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True,
            )
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self._server.poll() is not None:
                last = log_path.read_text(errors="replace").strip().splitlines()[-1:] or ["(no output)"]
                raise ServerError(f"the labelling server did not start: {last[0].removeprefix('reedrl: error: ')}")
            try:
                with urllib.request.urlopen(self._health_url, timeout=1):
                    break
            except OSError:
                time.sleep(0.1)
        else:
            raise ServerError(f"the labelling server did not answer on {self.url} within 60 s (see {log_path})")
        if not self._announced:
            self._announced = True
            if self.token:  # printed once: the page swaps it for a cookie
                self.log(f"label this run at {self.url}?token={self.token}")
            else:
                self.log(f"label this run at {self.url}")
            if not is_loopback(self.config.host):
                token = f"?token={self.token}" if self.token else ""
                self.log(f"or from your machine over SSH: ssh -L {self.port}:localhost:{self.port} THIS_HOST, "
                         f"then http://localhost:{self.port}/{token}")


def run_invites(path: Path, names: list[str], rotate: bool = False) -> dict[str, str]:
    """Each invited labeller's own token (``reedrl label --invite NAME``), kept owner-only in
    ``RUN/human/invites.json`` so a restart keeps every link working; ``rotate`` replaces them
    all. A name must be a labeller name the page accepts."""
    for name in names:
        if not re.fullmatch(r"[A-Za-z0-9_.-]{1,32}", name):
            raise ConfigError(f"--invite {name!r}: a labeller name is 1-32 letters, digits, '_', '.' or '-'")
    kept: dict[str, str] = {} if rotate or not path.is_file() else json.loads(path.read_text())
    added = {name: secrets.token_urlsafe(24) for name in names if name not in kept}
    if added or (rotate and path.is_file()):
        kept.update(added)
        temporary = path.with_suffix(".tmp")
        temporary.unlink(missing_ok=True)
        descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(descriptor, "w") as f:
            json.dump(kept, f)
        os.replace(temporary, path)
    return kept


def run_token(path: Path, rotate: bool = False) -> str:
    """The run's generated token, kept (owner-only) so a resumed trainer's server and
    ``reedrl label`` accept the labellers' cookies; never written to the config or the logs but
    for the one URL line. ``rotate``: replace it (``reedrl label --new-token``)."""
    if rotate:
        path.unlink(missing_ok=True)
    if path.is_file():
        return path.read_text().strip()
    token = secrets.token_urlsafe(24)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "w") as f:
        f.write(token)
    return token


def _concat(segments: list[Segments]) -> Segments:
    frames = None if segments[0].frames is None else np.concatenate([s.frames for s in segments])  # type: ignore[misc]
    return Segments(
        np.concatenate([s.obs for s in segments]), np.concatenate([s.actions for s in segments]),
        np.concatenate([s.true_rewards for s in segments]), np.concatenate([s.start_indices for s in segments]), frames,
    )
