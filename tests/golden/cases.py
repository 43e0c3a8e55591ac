"""The golden runs (issue 27): short runs of every method, on the toy task and on walker, whose
run directories the code must reproduce file for file (timing columns aside) while it is
reorganised. ``python -m tests.golden.make`` (re)writes ``tests/golden/expected/``; only do that when
a change is *meant* to change results, and say so in the commit."""

from __future__ import annotations

import os

from tests.conftest import TINY

# Every kernel path pinned to the same instruction set, whichever CPU runs the test: ATen's
# vectorised kernels, MKL's BLAS, oneDNN, and numpy's OpenBLAS and SIMD dispatch (AVX-512
# machines would otherwise sum in other orders than the AVX2 one the goldens were made on).
PINNED_ENV = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "AVX2,STRICT",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL AVX512_SPR",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}

_TOY = ["toy/point-reach", "--steps", "2000", "--set", "pebble.feedback=40", "--set", "pebble.queries_per_session=20",
        "--set", "reward.max_epochs=5", "--set", "sac.batch_size=64", "--set", "checkpoint_every=500"]
_WALKER = ["walker-walk", "--steps", "900", *TINY]
_REED = ["--set", "reed.epochs=2", "--set", "reed.batch_size=64"]
_TOY_PPO = ["toy/point-reach", "--steps", "4800", "--set", "pebble.feedback=40", "--set", "pebble.queries_per_session=20",
            "--set", "eval_every=1600", "--set", "checkpoint_every=800"]
_WALKER_PPO = [
    "walker-walk", "--steps", "1200", "--set", "pebble.feedback=20",
    "--set", "episode_length=50", "--set", "eval_every=600", "--set", "eval_episodes=1", "--set", "checkpoint_every=300",
    "--set", "prefppo.num_envs=6", "--set", "ppo.n_steps=50", "--set", "prefppo.unsup_steps=300",
    "--set", "pebble.session_every=300", "--set", "pebble.queries_per_session=10", "--set", "pebble.segment_length=10",
    "--set", "ppo.hidden_units=32", "--set", "ppo.batch_size=64", "--set", "ppo.n_epochs=2", "--set", "ppo.unsuper_n_epochs=2",
    "--set", "reward.max_epochs=2", "--set", "reward.hidden_units=32", "--set", "threads=1",
]
_METHODS = {
    "pebble-reed-contrastive-rune": ["--algo", "pebble", "--aux", "reed-contrastive", "--bonus", "rune", *_REED],
    "surf": ["--algo", "pebble", "--reward-trainer", "surf", "--set", "surf.reward_update=20", "--set", "surf.inv_label_ratio=3"],
    "mrn": ["--algo", "pebble", "--reward-trainer", "mrn", "--set", "mrn.num_meta_steps=100"],
    "sac": ["--algo", "sac"],
}
_PPO_METHODS = {
    "prefppo-reed-contrastive": ["--algo", "prefppo", "--aux", "reed-contrastive", *_REED],
    "ppo": ["--algo", "ppo"],
}


_TOY_HUMAN = ["toy/point-reach", "--steps", "2000", "--set", "pebble.feedback=16", "--set", "pebble.queries_per_session=8",
              "--set", "reward.max_epochs=5", "--set", "sac.batch_size=64", "--set", "checkpoint_every=500",
              "--set", "human.clip_size=32", "--set", "threads=1"]

CASES: dict[str, list[str]] = {
    **{f"toy-{name}": ["train", *_TOY, *method, "--set", "threads=1"] for name, method in _METHODS.items()},
    **{f"walker-{name}": ["train", *_WALKER, *method] for name, method in _METHODS.items()},
    **{f"toy-{name}": ["train", *_TOY_PPO, *method, "--set", "threads=1"] for name, method in _PPO_METHODS.items()},
    **{f"walker-{name}": ["train", *_WALKER_PPO, *method] for name, method in _PPO_METHODS.items()},
    # The human teacher in wait mode, answered over HTTP by a script as the oracle would.
    "toy-pebble-human": ["train", *_TOY_HUMAN, "--algo", "pebble", "--teacher", "human"],
}
"""Case name -> ``reedrl`` arguments (``--out``/``--name`` are added)."""


def pinned_env(base: dict[str, str]) -> dict[str, str]:
    return {**base, **PINNED_ENV, "PYTHONHASHSEED": "0", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


HUMAN_CASES: dict[str, int] = {"toy-pebble-human": 16}
"""Cases labelled by a scripted person: case -> the queries it answers over HTTP. Their
``human/`` folder (the store's timestamps, clips, the token) is compared as the store's
answers only (``human/answers``: query, session, index, side shown, choice, labeller)."""
