"""Deterministic evaluation, the same for every loop (SPEC.md / B-Pref: every ``eval_every``
steps, ``eval_episodes`` episodes, ground-truth returns and success flags)."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from reedrl.algorithms.loop import Callback, LoopSchedule, LoopState
from reedrl.utils.rng import derive_seed


def evaluate_policy(
    env: gym.Env, act: Callable[[np.ndarray], np.ndarray], schedule: LoopSchedule, evaluation: int
) -> tuple[np.ndarray, np.ndarray]:
    """``schedule.eval_episodes`` episodes of ``act`` (obs -> action, deterministic) on ``env``,
    reset with seeds derived from (run seed, evaluation, episode): returns and success flags."""
    returns, successes = [], []
    for episode in range(schedule.eval_episodes):
        obs, _ = env.reset(seed=derive_seed(schedule.seed, "eval", evaluation, episode))
        total, success, done = 0.0, 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(obs))
            total += float(reward)
            success = max(success, float(info.get("success", 0.0)))
            done = terminated or truncated
        returns.append(total)
        successes.append(success)
    return np.asarray(returns), np.asarray(successes)


def maybe_evaluate(
    state: LoopState,
    schedule: LoopSchedule,
    evaluate: Callable[[], tuple[np.ndarray, np.ndarray]],
    emit: Callback,
    final: bool = False,
) -> None:
    """Evaluate when the next ``eval_every`` boundary is reached (or, with ``final``, when steps
    were taken since the last one); record it in ``state`` and emit ``eval``."""
    due = state.step >= (state.evaluations + 1) * schedule.eval_every
    if not due and not (final and state.evaluations * schedule.eval_every < state.step):
        return
    returns, successes = evaluate()
    state.evaluations = max(state.evaluations + 1, state.step // schedule.eval_every)
    state.last_eval_return = float(np.mean(returns))
    state.last_eval_success = float(np.mean(successes))
    emit("eval", state, {"returns": returns, "successes": successes})
