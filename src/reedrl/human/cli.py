"""The human-labelling commands of the ``reedrl`` CLI (``label``; ``preferences --teacher-fit``)."""

from __future__ import annotations

import secrets
import sys
from pathlib import Path
from typing import Any

from reedrl.human.config import HumanConfig, is_loopback
from reedrl.human.server import serve


def label_command(run_dir: Path, host: str, port: int, token: str | None, relabel: bool = False,
                  export: Path | None = None) -> int:
    """``reedrl label RUN_DIR``: a labelling server on a running or finished run's store, in
    the foreground (Ctrl-C stops it; answers are durable as they are given). ``relabel``:
    first reopen every query for one more labeller; ``export``: write every answered query to
    an ``.npz`` (as ``reedrl preferences --export``) instead of serving."""
    from reedrl.errors import RunDirectoryError
    from reedrl.human.export import export_store
    from reedrl.human.server import open_run

    HumanConfig(host=host, port=port, token=token or "")  # the same checks as --set human.*
    if export is not None:
        open_run(run_dir)[0].close()  # a one-line error without a store
        try:
            count = export_store(run_dir, export)
        except ValueError as exc:
            raise RunDirectoryError(str(exc)) from None
        print(f"exported {count} answered queries: {export}")
        return 0
    if relabel:
        store = open_run(run_dir)[0]
        print(f"reopened {store.reopen_all()} queries for one more labeller each", flush=True)
        store.close()
    open_run(run_dir)[0].close()  # the run directory first: a folder that is not a run is not "port in use"
    if not token and not is_loopback(host):
        token = secrets.token_urlsafe(24)

    def announce(bound_host: str, bound_port: int) -> None:
        url = f"http://{bound_host}:{bound_port}/"
        print(f"label {run_dir} at {url}" + (f"?token={token}" if token else ""), flush=True)
        print("answers are saved as they are given; Ctrl-C stops the server", file=sys.stderr, flush=True)

    serve(run_dir, host, port, token, announce=announce)
    return 0


def teacher_fit_command(run_dir: Any) -> None:
    """``reedrl preferences RUN --teacher-fit``: print each labeller's fitted B-Pref scalars
    (also in ``RUN/human/teacher_fit.json``) and how to rerun with that synthetic teacher."""
    from reedrl.envs import make_env
    from reedrl.errors import RunDirectoryError
    from reedrl.human.fit import fit_run

    config = run_dir.config
    if not (run_dir.path / "human" / "labels.sqlite").is_file():
        raise RunDirectoryError(f"{run_dir.path} has no human answers to fit (train with --teacher human)")
    episode_length = make_env(config.task, seed=0, episode_length=config.episode_length, env_kwargs=config.env_kwargs).episode_length
    try:
        fits = fit_run(run_dir.path, config.pebble.segment_length, episode_length)
    except ValueError as exc:
        raise RunDirectoryError(str(exc)) from None
    print("teacher fit (B-Pref scalars that best explain each labeller; beta inf = deterministic):")
    print(f"  {'labeller':<16} {'answers':>7} {'beta':>7} {'eps_mistake':>11} {'gamma':>5} {'eps_equal':>9} "
          f"{'left_bias':>9} {'left_share':>10} {'oracle_agree':>12}")
    for fit in fits:
        print(f"  {fit.labeller:<16} {fit.answers:>7} {fit.beta:>7.3g} {fit.eps_mistake:>11.3f} {fit.gamma:>5.2f} "
              f"{fit.eps_equal:>9.3f} {fit.position_bias:>9.2f} {fit.left_share:>10.2f} {fit.agreement_with_oracle:>12.2f}")
    overrides = ", ".join(f"{k}: {v}" for k, v in fits[-1].overrides().items())
    print(f"rerun with the fitted synthetic teacher: --teacher oracle --set pebble.teacher_overrides='{{{overrides}}}'")
    print(f"written: {run_dir.path / 'human' / 'teacher_fit.json'}")
