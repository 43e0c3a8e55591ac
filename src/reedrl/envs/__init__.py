"""Benchmark environments: DeepMind Control Suite and Meta-World MT1, by task name.

>>> env = make_env("walker-walk", seed=0)          # -> "dmc/walker-walk"
>>> obs, info = env.reset(seed=1)
"""

from reedrl.envs.registry import canonical_task_name, list_tasks, make_env

__all__ = ["canonical_task_name", "list_tasks", "make_env"]
