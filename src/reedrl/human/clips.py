"""Clips of a query's two segments, rendered ahead of the labellers from stored simulator states.

Nothing is rendered while training: the replay buffer keeps each step's simulator state
(``physics.get_state()`` on DMC: qpos, qvel, act; 18 float64 for walker) when the teacher is
human, and the trainer posts each query with its segments' states. The labelling server renders
every posted query's two clips at once, a session as soon as it is posted, by a pool of render
processes (:class:`ClipCache`), into ``RUN/human/clips/``: a labeller who answers every 2 s
finds the next clips ready. Files there are named by query id and side only, so no part of a
request ever becomes a path.

Video: H.264 (libx264, yuv420p, ``+faststart``) MP4 through imageio-ffmpeg's bundled ffmpeg,
which every browser plays (OpenCV wheels often lack an H.264 encoder); ``clip_size`` square
(256 by default), at a fixed ``fps`` (a walker segment lasts 1.25 s in real time: too short to
judge, so clips play slower and the page says by how much).
"""

from __future__ import annotations

import functools
import os
import subprocess
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reedrl.errors import ReedrlError
from reedrl.human.store import LabelStore

StateCapture = Callable[[Any], np.ndarray]
"""Reads the simulator state of an env ``(P,)`` float64, for the replay buffer."""


class ClipError(ReedrlError):
    """A clip that cannot be made (no ffmpeg, a task without simulator states)."""


@functools.cache
def ffmpeg_exe() -> str:
    """The ffmpeg binary imageio-ffmpeg uses, checked to run; a one-line error otherwise."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ClipError("the human teacher needs the reedrl[human] extra: pip install 'reedrl[human]'") from None
    try:
        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError as exc:
        raise ClipError(f"ffmpeg is unavailable ({exc}); reinstall imageio-ffmpeg or set IMAGEIO_FFMPEG_EXE") from None
    try:
        subprocess.run([exe, "-version"], capture_output=True, timeout=30, check=True)
    except (OSError, subprocess.SubprocessError) as exc:
        raise ClipError(f"ffmpeg is unavailable: {exe} does not run ({exc.__class__.__name__}); "
                        "reinstall imageio-ffmpeg or set IMAGEIO_FFMPEG_EXE") from None
    return exe


def encode_mp4(frames: np.ndarray, path: Path, fps: float) -> None:
    """``frames (T, H, W, 3) uint8`` -> H.264 MP4 at ``path`` (written to a temporary name,
    then renamed, so a reader never sees half a file)."""
    import imageio_ffmpeg

    frames = np.ascontiguousarray(frames, dtype=np.uint8)
    assert frames.ndim == 4 and frames.shape[-1] == 3, frames.shape
    height, width = frames.shape[1:3]
    ffmpeg_exe()
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp.mp4")
    writer = imageio_ffmpeg.write_frames(
        str(temporary), (width, height), fps=fps, codec="libx264", pix_fmt_out="yuv420p", quality=None,
        macro_block_size=1, ffmpeg_log_level="error",
        output_params=["-preset", "veryfast", "-crf", "23", "-movflags", "+faststart", "-threads", "1"],
    )
    writer.send(None)
    for frame in frames:
        writer.send(frame)
    writer.close()
    os.replace(temporary, path)


# ---------------------------------------------------------------------- per-suite states
def state_capture(task: str) -> StateCapture:
    """How to read ``task``'s simulator state from its env (see :func:`state_dim`)."""
    suite = task.partition("/")[0]
    if suite == "dmc":
        return lambda env: np.array(env.unwrapped.dmc_env.physics.get_state(), dtype=np.float64)
    if suite == "toy":
        return lambda env: np.array(env.unwrapped._position, dtype=np.float64)
    if suite == "metaworld":
        # The MjData that moves (joints, velocities, the gripper's mocap body); where the task
        # put its objects and goal lives in the model, which a renderer built with the run's env
        # seed reproduces (the goal is fixed for a run's life).
        def capture(env: Any) -> np.ndarray:
            data = env.unwrapped.data
            return np.concatenate([data.qpos, data.qvel, data.mocap_pos.ravel(), data.mocap_quat.ravel()]).astype(np.float64)

        return capture

    # Any other task: a MuJoCo env's (qpos, qvel) (reedrl.envs.mujoco_view), else one line why.
    def mujoco_state(env: Any) -> np.ndarray:
        from reedrl.envs import mujoco_view

        mujoco_view.require_mujoco_env(env, task, "human labelling (pebble.teacher=human, human.record)")
        return mujoco_view.get_state(env)

    return mujoco_state


def state_dim(task: str, env: Any) -> int:
    """Size of one simulator state of ``task`` (``env`` is any env of it)."""
    return int(state_capture(task)(env).shape[0])


class Renderer:
    """Frames of simulator states: ``render(states (l, P)) -> (l, size, size, 3) uint8``."""

    def __init__(self, task: str, size: int, episode_length: int | None = None, env_seed: int = 0,
                 env_kwargs: dict[str, Any] | None = None, quality: str = "full") -> None:
        self.task, self.size, self.quality = task, size, quality
        # human.clip_quality=fast: no shadows (DMC, MetaWorld) and no multisampling.
        self._shadows = quality == "full"
        self._dmc_flags = None if self._shadows else {"shadow": False}
        self.suite = task.partition("/")[0]
        self._env: Any = None
        self._episode_length, self._env_seed, self._env_kwargs = episode_length, env_seed, dict(env_kwargs or {})
        # dmc, metaworld and toy have their own paths; any other task is a MuJoCo env's
        # (reedrl.envs.mujoco_view: restore (qpos, qvel), render its own camera).
        self.mujoco = self.suite not in ("dmc", "metaworld", "toy")

    def warm(self) -> None:
        if self.suite == "dmc":
            self._physics().render(self.size, self.size, camera_id=0, render_flag_overrides=self._dmc_flags)
        elif self.suite == "metaworld":
            self._metaworld_frame(None)
        elif self.mujoco:
            from reedrl.envs import mujoco_view

            mujoco_view.render_rgb(self._make_env(), self.size)

    def _make_env(self) -> Any:
        if self._env is None:
            os.environ.setdefault("MUJOCO_GL", "egl")
            from reedrl.envs import make_env

            # MetaWorld: the run's construction seed gives the run's task (goal, object
            # placement), and a reset puts them into the model.
            self._env = make_env(self.task, seed=self._env_seed, episode_length=self._episode_length, env_kwargs=self._env_kwargs)
            if self.suite == "metaworld" or self.mujoco:
                self._env.reset()
            if self.mujoco:
                from reedrl.envs import mujoco_view

                mujoco_view.require_mujoco_env(self._env, self.task, "human labelling")
            if not self._shadows:
                # Multisampling (MuJoCo's default 4 samples) doubles llvmpipe's time per frame
                # (walker, 256 px: 17 vs 34 ms, measured); edges barely differ. Read when the GL
                # context is made, i.e. the first render, which comes after this.
                model = self._physics().model if self.suite == "dmc" else getattr(self._env.unwrapped, "model", None)
                if model is not None:
                    model.vis.quality.offsamples = 0
        return self._env

    def _physics(self) -> Any:
        return self._make_env().unwrapped.dmc_env.physics

    def _metaworld_frame(self, state: np.ndarray | None) -> np.ndarray:
        import mujoco

        from reedrl.envs.pixels import _metaworld_rgb

        sawyer = self._make_env().unwrapped
        model, data = sawyer.model, sawyer.data
        if state is not None:
            sizes = np.cumsum([model.nq, model.nv, 3 * model.nmocap])
            qpos, qvel, mocap_pos, mocap_quat = np.split(state, sizes)
            data.qpos[:], data.qvel[:] = qpos, qvel
            data.mocap_pos[:], data.mocap_quat[:] = mocap_pos.reshape(-1, 3), mocap_quat.reshape(-1, 4)
            mujoco.mj_forward(model, data)
        return np.ascontiguousarray(_metaworld_rgb(sawyer, self.size, self._shadows)[::-1, ::-1])  # the camera is upside down

    def render(self, states: np.ndarray) -> np.ndarray:
        states = np.asarray(states, np.float64)
        if self.suite == "toy":
            return np.stack([_toy_frame(state, self.size) for state in states])
        if self.suite == "metaworld":
            return np.stack([self._metaworld_frame(state) for state in states])
        if self.mujoco:
            from reedrl.envs import mujoco_view

            env, frames = self._make_env(), []
            for state in states:
                mujoco_view.set_state(env, state)
                frames.append(mujoco_view.render_rgb(env, self.size))
            return np.stack(frames)
        physics = self._physics()
        frames = []
        for state in states:
            with physics.reset_context():  # set_state, then mj_forward: positions of bodies and cameras
                physics.set_state(state)
            frames.append(physics.render(self.size, self.size, camera_id=0, render_flag_overrides=self._dmc_flags))
        return np.stack(frames)


def _toy_frame(state: np.ndarray, size: int) -> np.ndarray:
    """The point of the toy task as a white square on grey, its goal as a green one."""
    frame = np.full((size, size, 3), 60, np.uint8)

    def square(xy: np.ndarray, color: tuple[int, int, int]) -> None:
        col, row = ((np.clip(xy, -1, 1) + 1) / 2 * (size - 1)).astype(int)
        row = size - 1 - row
        r = max(1, size // 24)
        frame[max(0, row - r) : row + r + 1, max(0, col - r) : col + r + 1] = color

    square(np.array([0.5, -0.5]), (40, 200, 40))
    square(state[:2], (250, 250, 250))
    return frame


def clip_workers(requested: int, trainer_threads: int | None, trainer_idle: bool) -> int:
    """Processes that render clips: ``requested`` when set (``human.render_workers``), else the
    cores this process may use, less the trainer's threads while it trains (``human.mode=async``;
    in ``wait`` mode, and once training ended, the trainer is idle and every core renders)."""
    if requested:
        return requested
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, cores if trainer_idle else cores - (trainer_threads or cores))  # 0/None: torch takes every core


@dataclass(frozen=True)
class RendererSpec:
    """What a render process needs to build its own :class:`Renderer` (picklable)."""

    task: str
    size: int
    episode_length: int | None = None
    env_seed: int = 0
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    quality: str = "fast"

    def build(self) -> Renderer:
        return Renderer(self.task, self.size, self.episode_length, self.env_seed, self.env_kwargs, quality=self.quality)


_WORKER_RENDERER: Renderer | None = None


def _start_worker(spec: RendererSpec, ready: Any) -> None:
    """A render process's start (with one llvmpipe thread: the processes are the parallelism,
    and llvmpipe's own threads would compete with them): its renderer built, its GL context
    made, then counted in ``ready``."""
    global _WORKER_RENDERER
    _WORKER_RENDERER = spec.build()
    _WORKER_RENDERER.warm()
    with ready.get_lock():
        ready.value += 1


def _render_clip(states: np.ndarray, path: str, fps: float) -> float:
    """In a render process: one segment's clip into ``path``; returns the seconds it took."""
    started = time.perf_counter()
    assert _WORKER_RENDERER is not None
    encode_mp4(_WORKER_RENDERER.render(states), Path(path), fps)
    return time.perf_counter() - started


class ClipCache:
    """Renders and caches the two clips of each query, ahead of the labellers.

    Every open query is rendered as soon as the trainer posts it (:meth:`watch`), a whole
    session at once, by a pool of ``workers`` processes (:func:`clip_workers`): each has its
    own simulator and GL context, and one clip is one task, so both clips of a query render at
    the same time. (Threads would not help: a GL context is bound to its thread and the render
    calls hold the GIL; two threads rendered no faster than one, measured.) ``workers=0``
    renders in one thread of this process, the plain reference the pool is tested against."""

    def __init__(self, store: LabelStore, folder: Path, renderer: Renderer | RendererSpec, fps: float, workers: int = 0) -> None:
        self.store, self.folder, self.fps, self.workers = store, Path(folder), fps, workers
        self.spec = renderer if isinstance(renderer, RendererSpec) else None
        # In-process rendering (workers=0) only: each render process builds its own from the spec.
        self.renderer: Renderer | None = None if workers else (renderer.build() if self.spec is not None else renderer)
        if workers and self.spec is None:
            raise ValueError("a pool of render processes needs a RendererSpec (each process builds its own renderer)")
        self.folder.mkdir(parents=True, exist_ok=True)
        self._pool: Any = None
        self._ready: Any = None
        self._futures: dict[int, Future[None]] = {}
        self._lock = threading.Lock()
        self.seconds: list[float] = []
        """Render time of each clip the pool made (seconds), for the statistics."""

    def _executor(self) -> Any:
        if self._pool is None:
            if self.workers:
                import multiprocessing

                # spawn: this process runs server threads, which fork would copy mid-flight.
                os.environ.setdefault("LP_NUM_THREADS", "1")
                context = multiprocessing.get_context("spawn")
                self._ready = context.Value("i", 0)
                self._pool = ProcessPoolExecutor(self.workers, mp_context=context, initializer=_start_worker,
                                                 initargs=(self.spec, self._ready))
            else:
                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="clips")
        return self._pool

    @property
    def ready(self) -> bool:
        """Whether every render process has started (its simulator loaded, its GL context made)."""
        return not self.workers or (self._ready is not None and self._ready.value >= self.workers)

    def path(self, query_id: int, segment: int) -> Path:
        assert isinstance(query_id, int) and segment in (1, 2)
        return self.folder / f"q{query_id:08d}-{segment}.mp4"

    def prefetch(self, query_id: int) -> Future[None]:
        """Start rendering ``query_id``'s clips in the background (no-op when done or under way)."""
        with self._lock:
            future = self._futures.get(query_id)
            if future is None or (future.done() and future.exception() is not None):
                future = self._submit(query_id)
                self._futures[query_id] = future
            return future

    def _submit(self, query_id: int) -> Future[None]:
        done: Future[None] = Future()
        missing = [segment for segment in (1, 2) if not self.path(query_id, segment).is_file()]
        if not missing:
            done.set_result(None)
            return done
        try:
            arrays = self.store.arrays(query_id)
            states = {segment: arrays.get(f"physics_{segment}") for segment in missing}
            if any(value is None for value in states.values()):
                raise ClipError(f"query {query_id} was stored without simulator states: it has no clip")
        except Exception as exc:  # noqa: BLE001 - reported through the future, as a render error is
            done.set_exception(exc)
            return done
        parts = [self._submit_clip(states[segment], self.path(query_id, segment)) for segment in missing]
        remaining = [len(parts)]

        def finished(part: Future[Any]) -> None:
            with self._lock:
                remaining[0] -= 1
                last = remaining[0] == 0
            if part.exception() is not None and not done.done():
                done.set_exception(part.exception())
            elif isinstance(part.result(), float):
                self.seconds.append(part.result())
            if last and not done.done():
                done.set_result(None)

        for part in parts:
            part.add_done_callback(finished)
        return done

    def _submit_clip(self, states: np.ndarray, path: Path) -> Future[Any]:
        if not self.workers:
            return self._executor().submit(self._render_here, states, path)
        try:
            return self._executor().submit(_render_clip, states, str(path), self.fps)
        except BrokenProcessPool:  # a render process died (killed, out of memory): a new pool
            self._pool = None
            return self._executor().submit(_render_clip, states, str(path), self.fps)

    def _render_here(self, states: np.ndarray, path: Path) -> float:
        assert self.renderer is not None
        started = time.perf_counter()
        encode_mp4(self.renderer.render(states), path, self.fps)
        return time.perf_counter() - started

    def get(self, query_id: int, segment: int, timeout: float = 120.0) -> Path:
        """The clip of the query's first (1) or second (2) segment, rendered if need be."""
        path = self.path(query_id, segment)
        if not path.is_file():
            self.prefetch(query_id).result(timeout=timeout)
        return path

    def warm(self) -> None:
        """Start the render processes now (each loads the simulator and makes its GL context,
        ~8 s for dm_control on a loaded 2-core machine), so the first clip does not wait for it."""
        pool = self._executor()
        if self.workers:
            for _ in range(self.workers):
                pool.submit(time.sleep, 0)  # each submit starts one more process, up to ``workers``
        elif self.renderer is not None:
            pool.submit(self.renderer.warm)

    def watch(self, ahead: int = 256, every: float = 0.5) -> None:
        """Render every open query (up to ``ahead``) as soon as the trainer posts it, in the
        order labellers are given them: a daemon thread polling the store."""

        def loop() -> None:
            while True:
                try:
                    for query_id in self.store.peek_next(after=0, count=ahead):
                        self.prefetch(query_id)
                except Exception:  # noqa: BLE001 - a store busy or closed: try again later
                    pass
                time.sleep(every)

        threading.Thread(target=loop, daemon=True, name="clips-watch").start()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
