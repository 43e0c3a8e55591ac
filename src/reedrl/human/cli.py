"""The human-labelling commands of the ``reedrl`` CLI (``label``; ``preferences --teacher-fit``)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from reedrl.human.config import HumanConfig, is_loopback
from reedrl.human.server import serve


def label_command(run_dir: Path, host: str, port: int, token: str | None, relabel: bool = False,
                  export: Path | None = None, new_token: bool = False, public: str | None = None,
                  invite: list[str] | None = None, stats: bool = False, include_gold: bool = False) -> int:
    """``reedrl label RUN_DIR``: a labelling server on a running or finished run's store, in
    the foreground (Ctrl-C stops it; answers are durable as they are given). ``relabel``:
    first reopen every query for one more labeller; ``export``: write every answered query to
    an ``.npz`` (as ``reedrl preferences --export``; gold queries only with ``include_gold``)
    instead of serving; ``stats``: print each labeller's statistics (:func:`print_stats`)
    instead of serving. On a non-loopback host without ``token`` the run's own token
    (``RUN/human/token``, the trainer's too) is used, so a restart logs no labeller out;
    ``new_token`` replaces it first."""
    from reedrl.errors import RunDirectoryError
    from reedrl.human.export import export_store
    from reedrl.human.server import live_server, open_run, public_url

    HumanConfig(host=host, port=port, token=token or "")  # the same checks as --set human.*
    if stats:
        store = _run_store(run_dir)
        try:
            print_stats(run_dir, store.labeller_stats())
        finally:
            store.close()
        return 0
    if export is not None:
        open_run(run_dir)[0].close()  # a one-line error without a store
        try:
            count = export_store(run_dir, export, include_gold=include_gold)
        except ValueError as exc:
            raise RunDirectoryError(str(exc)) from None
        print(f"exported {count} answered queries: {export}")
        return 0
    if relabel:
        store = open_run(run_dir)[0]
        print(f"reopened {store.reopen_all()} queries for one more labeller each", flush=True)
        store.close()
    store = open_run(run_dir)[0]  # the run directory first: a folder that is not a run is not "port in use"
    served = live_server(store, port)
    store.close()
    from reedrl.human.teacher import run_invites, run_token

    if served is not None and not invite:
        # Its trainer (or another `reedrl label`) serves it already: say where, do not fail on the port.
        kept = Path(run_dir) / "human" / "token"
        link = served["url"] + (f"?token={kept.read_text().strip()}" if kept.is_file() else "")
        print(f"label {run_dir}: already served at {link} (process {served['pid']})", flush=True)
        return 0

    if not token and (invite or not is_loopback(host)):
        token = run_token(Path(run_dir) / "human" / "token", rotate=new_token)
    invites = run_invites(Path(run_dir) / "human" / "invites.json", invite or [], rotate=new_token)

    def announce(bound_host: str, bound_port: int) -> None:
        url = public_url(bound_host, bound_port, public)
        print(f"label {run_dir} at {url}" + (f"?token={token}" if token else ""), flush=True)
        for name in invite or []:
            print(f"invite {name}: {url}?token={invites[name]}", flush=True)
        print("answers are saved as they are given; Ctrl-C stops the server", file=sys.stderr, flush=True)

    serve(run_dir, host, port, token, announce=announce, public=public, invites={n: invites[n] for n in invite or []})
    return 0


def _run_store(run_dir: Path) -> Any:
    """The run's labelling store alone (no clip renderer: statistics need none)."""
    from reedrl.human.server import open_run
    from reedrl.human.store import LabelStore

    path = Path(run_dir) / "human" / "labels.sqlite"
    if not path.is_file():
        open_run(run_dir)  # raises the one-line "no labelling store" error, before building anything
    return LabelStore(path)


def print_stats(run_dir: Path, stats: dict[str, Any]) -> None:
    """``reedrl label RUN --stats``: one row per labeller of :meth:`LabelStore.labeller_stats`
    (answers, skips, equal, median seconds per label, gold accuracy with its 95% Wilson
    interval, agreement with the other labellers); ``-`` where there is nothing to measure."""

    def number(value: float | None, digits: int = 2) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    print(f"labellers of {run_dir}: {stats['queries']} queries, {stats['gold_queries']} of them gold")
    if not stats["labellers"]:
        print("  no answers yet")
        return
    print(f"  {'labeller':<16} {'answers':>7} {'skips':>5} {'equal':>5} {'s/label':>7} {'gold':>9} {'gold acc':>8} "
          f"{'95% interval':>14} {'agree':>5} {'of':>5}")
    for row in stats["labellers"]:
        interval = row["gold_interval"]
        median = None if row["ms_median"] is None else row["ms_median"] / 1000.0
        gold = f"{row['gold_correct']}/{row['gold_answers']}"
        bounds = "-" if interval is None else f"[{interval[0]:.2f}, {interval[1]:.2f}]"
        print(f"  {row['labeller']:<16} {row['answers']:>7} {row['skips']:>5} {row['equals']:>5} {number(median, 1):>7} "
              f"{gold:>9} {number(row['gold_accuracy']):>8} {bounds:>14} {number(row['agreement']):>5} "
              f"{row['agreement_answers']:>5}")
    print("gold: right / answered gold queries; gold acc: right / gold answers that chose a side (an equal or a "
          "skip is neither right nor wrong), with its 95% Wilson interval")
    print("agree: share of (answer, another labeller's answer) pairs that match, over the answers (of) to queries "
          "another labeller answered too (skips aside)")


def teacher_fit_command(run_dir: Any) -> None:
    """``reedrl preferences RUN --teacher-fit``: print each labeller's fitted B-Pref scalars
    (also in ``RUN/human/teacher_fit.json``) and how to rerun with that synthetic teacher."""
    from reedrl.envs import make_env
    from reedrl.errors import RunDirectoryError
    from reedrl.human.fit import MIN_FIT_ANSWERS, fit_run

    config = run_dir.config
    if not (run_dir.path / "human" / "labels.sqlite").is_file():
        raise RunDirectoryError(f"{run_dir.path} has no human answers to fit (train with --teacher human)")
    episode_length = make_env(config.task, seed=0, episode_length=config.episode_length, env_kwargs=config.env_kwargs).episode_length
    try:
        fits = fit_run(run_dir.path, config.pebble.segment_length, episode_length)
    except ValueError as exc:
        raise RunDirectoryError(str(exc)) from None
    print("teacher fit (B-Pref scalars that best explain each labeller; beta inf = deterministic;")
    print("[low, high]: 95% bootstrap interval, 200 resamples of the labeller's answers):")
    print(f"  {'labeller':<16} {'answers':>7} {'beta':>7} {'eps_mistake':>11} {'95% interval':>14} {'gamma':>5} "
          f"{'eps_equal':>9} {'left_bias':>9} {'left_share':>10} {'oracle_agree':>12} {'95% interval':>14}")
    for fit, intervals in fits:
        mistake, agree = intervals["eps_mistake"], intervals["agreement_with_oracle"]
        print(f"  {fit.labeller:<16} {fit.answers:>7} {fit.beta:>7.3g} {fit.eps_mistake:>11.3f} "
              f"{f'[{mistake[0]:.2f}, {mistake[1]:.2f}]':>14} {fit.gamma:>5.2f} {fit.eps_equal:>9.3f} "
              f"{fit.position_bias:>9.2f} {fit.left_share:>10.2f} {fit.agreement_with_oracle:>12.2f} "
              f"{f'[{agree[0]:.2f}, {agree[1]:.2f}]':>14}")
        if fit.answers < MIN_FIT_ANSWERS:
            print(f"warning: {fit.labeller}: a fit from {fit.answers} answers (fewer than {MIN_FIT_ANSWERS}) says little; "
                  "see its intervals", file=sys.stderr)
    overrides = ", ".join(f"{k}: {v}" for k, v in fits[-1][0].overrides().items())
    print(f"rerun with the fitted synthetic teacher: --teacher oracle --set pebble.teacher_overrides='{{{overrides}}}'")
    print(f"written: {run_dir.path / 'human' / 'teacher_fit.json'}")
