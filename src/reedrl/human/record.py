"""Recording a synthetic-teacher run's queries for people to relabel later (``human.record``).

A run labelled by a B-Pref teacher keeps, with ``--set human.record=true``, each session's
queries and their segments' simulator states in the same labelling store a human-labelled run
uses (``RUN/human/labels.sqlite``). ``reedrl label RUN`` then serves them in the browser, during
training or after it, and ``reedrl label RUN --export F`` / ``reedrl preferences RUN
--teacher-fit`` read the answers as for a human run. The answers never reach the trainer: the
run learns from its synthetic labels, exactly as without recording (the recorder draws no
random numbers and changes nothing the loop reads).

It is a :class:`~reedrl.algorithms.hooks.LoopHook`: after the session's labels are in the
durable preference log, it posts that session's queries (their keys are (session, index, start
indices), so a resumed run that repeats the session posts nothing twice).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from reedrl.algorithms.hooks import LoopHook, SessionContext
from reedrl.human.config import HumanConfig
from reedrl.human.store import PostedQuery
from reedrl.human.teacher import open_run_store, real_fps, shown_swapped


class QueryRecorder(LoopHook):
    """Posts every session's queries to the run's labelling store (see the module docstring).

    ``window``: steps stored on each side of the labelled centre (SURF's w): the clips show the
    centre ``segment_length`` steps the synthetic teacher judged."""

    def __init__(self, run_dir: Path, config: HumanConfig, task: str, seed: int, segment_length: int,
                 episode_length: int | None, fps_real: float | None, window: int = 0,
                 env_kwargs: dict[str, Any] | None = None) -> None:
        self.store = open_run_store(run_dir, config, task, seed, episode_length, fps_real, env_kwargs)
        self.store.set_meta(recorded_teacher=True)
        self.seed, self.segment_length, self.window = seed, segment_length, window

    @classmethod
    def for_run(cls, config: Any, run_dir: Path, window: int = 0) -> QueryRecorder:
        """The recorder of a run (``config``: its :class:`~reedrl.runs.config.RunConfig`)."""
        from reedrl.envs import make_env

        env = make_env(config.task, seed=0, episode_length=config.episode_length, env_kwargs=config.env_kwargs)
        return cls(run_dir, config.human, config.task, config.seed, config.pebble.segment_length,
                   config.episode_length, real_fps(config.task, env), window=window, env_kwargs=config.env_kwargs)

    def after_reward_update(self, context: SessionContext) -> dict[str, float]:
        pairs, indices = context.preferences.session_queries(context.session)
        if len(indices) == 0:
            return {}
        length, buffer = self.segment_length, context.buffer
        physics_1 = buffer.segment_sim_states(pairs.first.start_indices + self.window, length)
        physics_2 = buffer.segment_sim_states(pairs.second.start_indices + self.window, length)
        posted = [
            PostedQuery(context.session, int(index), context.step, pairs.subset(np.array([row])), physics_1[row],
                        physics_2[row], swapped=shown_swapped(self.seed, context.session, int(index)))
            for row, index in enumerate(indices)
        ]
        self.store.post(posted)
        return {"human/recorded_queries": float(len(posted))}

    def close(self) -> None:
        self.store.set_meta(trainer_status="finished")
        self.store.close()
