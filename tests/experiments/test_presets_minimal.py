"""Presets state only what differs (issue 27, item 5): a preset value that equals what the
rows before it (or the field's default) already give, for every run it applies to, is a
restated default and fails here. Citations of defaults live on the fields' docstrings."""

import itertools

from reedrl.runs.config import RunConfig
from reedrl.runs.presets import TASK_PRESETS, preset_layers

TASKS = [*TASK_PRESETS, "toy/point-reach", "dmc/cartpole-swingup", "metaworld/reach-v3", "gym/Hopper-v5", "gym/Pendulum-v1"]
CONTEXTS = list(itertools.product(
    TASKS, ["sac", "pebble", "ppo", "prefppo"], ["paper", "bpref", "demo", "mlreed"],
    [("none", False), ("reed-contrastive", False), ("reed-distillation", False), ("none", True),
     ("image-aug-contrastive", True)], ["bt", "surf", "mrn"],
))


def _defaults() -> dict:
    flat = {}

    def walk(node, prefix=""):
        for key, value in node.items():
            if isinstance(value, dict) and key not in ("env_kwargs", "teacher_overrides"):
                walk(value, f"{prefix}{key}.")
            else:
                flat[f"{prefix}{key}"] = list(value) if isinstance(value, tuple) else value
    walk(RunConfig(task="toy/point-reach").to_dict())
    return flat


def restated_values() -> list[str]:
    """``TABLE[row] key = value`` for every preset value that changes no run it applies to."""
    defaults = _defaults()
    needed: dict[tuple[str, str], bool] = {}
    for task, algo, profile, (aux, pixels), trainer in CONTEXTS:
        current = dict(defaults)
        for label, row in preset_layers(task, algo, profile, aux, pixels, trainer):
            for key, value in row.items():
                entry = (label, key)
                needed[entry] = needed.get(entry, False) or current.get(key) != value
                current[key] = value
    return sorted(f"{label} {key}" for (label, key), used in needed.items() if not used)


def test_no_preset_restates_a_default():
    assert restated_values() == []
