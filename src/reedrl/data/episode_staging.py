"""Episodes of a vectorised env, written to a :class:`ReplayBuffer` whole when they end.

The replay buffer's episode index assumes one episode at a time (its rows in order). A vector
env interleaves ``n_envs`` episodes step by step, so each env's steps are staged here and
appended to the buffer, in order, when that env's episode ends (PrefPPO's transition store:
segments for queries, REED's (s_t, a_t, s_{t+k}), the teacher's reference returns). Only
complete episodes reach the buffer, which is all those readers use.
"""

from __future__ import annotations

import numpy as np

from reedrl.data.replay import ReplayBuffer


class EpisodeStaging:
    """Stages ``num_envs`` running episodes; :meth:`add` takes one vector step."""

    def __init__(self, buffer: ReplayBuffer, num_envs: int) -> None:
        self.buffer, self.num_envs = buffer, num_envs
        self._steps: list[list[tuple]] = [[] for _ in range(num_envs)]

    def add(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        true_rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        episode_end: np.ndarray,
        bonuses: np.ndarray | None = None,
        sim_states: np.ndarray | None = None,
    ) -> int:
        """One step of every env (arrays with a leading ``num_envs`` axis); the episodes that
        end here go to the buffer. Returns how many ended. ``sim_states``: each env's simulator
        state of ``obs`` (a buffer that keeps them, for the human teacher's clips)."""
        ended = 0
        for i in range(self.num_envs):
            bonus = 0.0 if bonuses is None else float(bonuses[i])
            sim_state = None if sim_states is None else sim_states[i].copy()
            self._steps[i].append(
                (obs[i].copy(), actions[i].copy(), float(rewards[i]), float(true_rewards[i]), next_obs[i].copy(), bool(terminated[i]),
                 bonus, sim_state)
            )
            if episode_end[i]:
                steps = self._steps[i]
                for t, (o, a, r, true_r, next_o, term, b, state) in enumerate(steps):
                    self.buffer.add(o, a, r, true_r, next_o, term, t == len(steps) - 1, bonus=b, sim_state=state)
                self._steps[i] = []
                ended += 1
        return ended

    @property
    def staged(self) -> int:
        """Steps of running episodes not yet in the buffer."""
        return sum(len(steps) for steps in self._steps)
