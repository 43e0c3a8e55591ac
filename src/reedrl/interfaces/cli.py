"""``reedrl`` command line: ``train``, ``train --resume``, ``tasks``, ``preferences``, ``sweep``, ``report``, ``label``.

Bad input (unknown names, impossible configs, unusable run directories) prints one line
``reedrl: error: ...`` and exits with code 2 without writing anything.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import typing
import warnings
from pathlib import Path
from typing import Any

from reedrl.errors import ProfileNote, ReedrlError, RunDirectoryError, RunWarning
from reedrl.runs.files import SUMMARY_FILE

EXIT_USAGE = 2
EXIT_IO = 1
EXIT_BROKEN_PIPE = 128 + 13  # as a Unix tool killed by SIGPIPE (``reedrl tasks | head -1``)


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one ``reedrl: error:`` line (not usage + message)."""

    def error(self, message: str) -> typing.NoReturn:
        print(f"reedrl: error: {self.prog.removeprefix('reedrl ')}: {message} (see {self.prog} --help)", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def _method_help(kind: str, default: str, lead: str = "") -> str:
    """A method flag's help: its registered choices (reedrl.registry), each with its line."""
    from reedrl import registry

    choices = "; ".join(f"{m.name}{' (default)' if m.name == default else ''}: {m.description}"
                        for m in registry.methods(kind).values())
    text = f"{lead}: {choices}" if lead else choices
    return text.replace("%", "%%")  # argparse formats help with %


def _field_help(key: str, note: str = "") -> str:
    """A flag's help: the docstring of the config field it sets (reedrl.runs.config)."""
    from reedrl.runs.config import field_docstring

    text = f"{field_docstring(key)} [{key}{'; ' + note if note else ''}]"
    return text.replace("%", "%%")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="reedrl", description="Preference-based RL: PEBBLE, REED and baselines.")
    sub = parser.add_subparsers(dest="command", required=True)

    train = sub.add_parser("train", help="train a run (or resume one with --resume RUN_DIR)")
    train.add_argument("task", nargs="?", help="task, e.g. walker-walk, dmc/cheetah-run, metaworld/button-press-v3; any gymnasium id "
                       "(gym/Hopper-v5) or env factory (mypkg.envs:make_env, a callable returning a gymnasium.Env)")
    train.add_argument("--resume", metavar="RUN_DIR", help="resume the run in RUN_DIR from its last checkpoint")
    train.add_argument("--accept-label-loss", action="store_true",
                       help="with --resume: go on although the preference log lacks labels its checkpoint counted "
                            "(missing or damaged; the damaged file is kept beside it)")
    train.add_argument("--algo", default="pebble", help=_method_help("algo", "pebble"))
    train.add_argument("--aux", default="none", help=_method_help("aux", "none", "reward auxiliary task"))
    train.add_argument("--bonus", help=_method_help("bonus", "none", "exploration bonus on the learned reward"))
    train.add_argument("--reward-trainer", help=_method_help("reward_trainer", "bt", "how the reward learns from labels"))
    train.add_argument("--reward-net", help=_method_help("reward_network", "base", "reward network"))
    train.add_argument("--reward-obs", help=_field_help("reward.obs", "the policy still acts on state; MUJOCO_GL defaults to egl"))
    train.add_argument("--profile", default="paper", help="preset bundle: paper (default), bpref (B-Pref's PrefPPO settings), demo (a few CPU minutes) or mlreed (the REED authors' code's own REED values, with --aux reed-*)")
    train.add_argument("--teacher", help=_method_help("teacher", "oracle", "who labels the queries"))
    train.add_argument("--sampler", help=_method_help("sampler", "disagreement", "query sampler"))
    train.add_argument("--feedback", type=int, help=_field_help("pebble.feedback", "M follows the paper's table"))
    train.add_argument("--reward-from", metavar="RUN_DIR", help="reward reuse: train SAC (--algo sac) on the frozen learned reward of a finished run")
    train.add_argument("--seed", type=int, default=0, help=_field_help("seed"))
    train.add_argument("--steps", type=int, help=_field_help("steps", "default: the task's preset"))
    train.add_argument("--device", default=None, help=_field_help("device"))
    train.add_argument("--out", default="runs", help="parent folder of run directories (default: runs)")
    train.add_argument("--name", help="run directory name (default: TASK-ALGO-sSEED)")
    train.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override any config field, e.g. --set sac.actor_lr=1e-3 --set pebble.session_every=5000",
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    train.add_argument("--print-config", action="store_true", help="print the resolved config and exit")

    sub.add_parser("tasks", help="list tasks and their presets")

    sweep = sub.add_parser("sweep", help="run a grid of runs from a YAML spec (skips finished runs, resumes killed ones)")
    sweep.add_argument("spec", help="sweep spec (YAML: name, out, profile, base, methods, grid; see README, Sweeps)")
    sweep.add_argument("--backend", default="local", help="local (default: a process pool on this machine) or ray")
    sweep.add_argument("--address", help="with --backend ray: an existing Ray cluster (default: start a local Ray instance)")
    sweep.add_argument("--workers", type=int, help="runs at a time (default: the machine's cores // --threads)")
    sweep.add_argument("--threads", type=int, default=1, help="torch threads per run (default: 1)")
    sweep.add_argument("--out", help="parent folder of the run directories (default: the spec's out)")
    sweep.add_argument("--only", metavar="SUBSTRING", help="only the runs whose name contains SUBSTRING")
    sweep.add_argument("--dry-run", action="store_true", help="list the runs (done / resumable / new) and their commands")

    prefs = sub.add_parser("preferences", help="summarise (and export) a run's preference labels")
    prefs.add_argument("run_dir", help="a run directory")
    prefs.add_argument("--export", metavar="FILE.npz", help="write every query and label to one .npz file "
                       "(a --teacher human run adds who answered each query, and how fast)")
    prefs.add_argument("--include-gold", action="store_true",
                       help="with --export, a --teacher human run with human.gold_per_session: add the answered gold "
                       "queries (never trained on) after the log's, and a boolean gold column")
    prefs.add_argument("--teacher-fit", action="store_true",
                       help="a --teacher human run: the B-Pref teacher scalars (beta, mistake rate, equal threshold, "
                       "gamma) and the left/right bias that best explain each labeller")

    label = sub.add_parser("label", help="serve a run's queries for labelling in the browser (a running or finished --teacher human or --set human.record=true run)")
    label.add_argument("run_dir", help="a run directory trained with --teacher human")
    label.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1; another address gets a token, generated and printed unless --token)")
    label.add_argument("--port", type=int, default=8765, help="TCP port (default 8765)")
    label.add_argument("--token", help="access token (default: none on loopback, otherwise the run's own, generated once and kept in RUN/human/token)")
    label.add_argument("--new-token", action="store_true", help="replace the run's kept token (logs every labeller out)")
    label.add_argument("--invite", action="append", metavar="NAME", help="print a link of NAME's own (repeatable): its holder labels only as NAME, the name fixed on the page; links are kept across restarts (--new-token replaces them)")
    label.add_argument("--public-url", metavar="URL", help="the URL labellers open (printed with the token; its host and origin are allowed), e.g. behind a TLS proxy; default: this machine's name for --host 0.0.0.0")
    label.add_argument("--relabel", action="store_true", help="offline relabelling: every query asks for one more labeller's answer")
    label.add_argument("--export", metavar="FILE.npz", help="write every answered query (as preferences --export) and exit")
    label.add_argument("--include-gold", action="store_true", help="with --export: the gold queries too (human.gold_per_session; "
                       "left out by default, as they were never trained on), with a boolean gold column")
    label.add_argument("--stats", action="store_true", help="print each labeller's answers, skips, equal answers, median seconds "
                       "per label, accuracy on the gold queries (human.gold_per_session) with its 95%% Wilson interval and "
                       "agreement with the other labellers, and exit")

    report = sub.add_parser("report", help="tables and figures (normalised returns, curves, stability, reuse) of runs")
    report.add_argument("runs_dir", nargs="+", metavar="RUNS",
                        help="folders searched (recursively) for run directories, or run directories; several are "
                             "reported together (a run found twice counts once)")
    report.add_argument("--out", help="output folder (default: RUNS/report; required with several RUNS)")
    report.add_argument("--teacher", help="teacher of the main table and curves (default: oracle, else the most common)")
    report.add_argument("--strict", action="store_true", help="a missing SAC or PPO reference (or unalignable run) is an error")
    report.add_argument("--include-unfinished", action="store_true", help="also report runs without summary.json")
    report.add_argument("--from-step", type=int, default=0, metavar="STEP",
                        help="normalised returns over the evaluation steps >= STEP only (default: all, as Eq. 6)")
    report.add_argument("--final-evaluation", action="store_true",
                        help="normalised returns at each run's last evaluation only (its final return over the "
                             "reference's there), for every table and statistic; not with --from-step")
    report.add_argument("--prefppo-reference", choices=("ppo", "sac"), default="ppo",
                        help="what PrefPPO's methods are normalised by: PPO on the ground truth (default, the same agent) or SAC")
    report.add_argument("--method-names", choices=("label", "derived"), default="label",
                        help="label (default): a run's label when set (a sweep's method key), else the name derived from its "
                             "config; derived: always the derived name, e.g. 'REED (contrastive) + SURF + RUNE'")
    return parser


def _train(args: argparse.Namespace) -> int:
    from reedrl.api import OPTION_KEYS, configure
    from reedrl.envs.pixels import default_gl_backend
    from reedrl.runs.config import parse_override
    from reedrl.runs.rundir import RunDirectory
    from reedrl.runs.train import check_components, new_run, train

    if args.resume:
        if args.task:
            raise ReedrlError("give either TASK or --resume RUN_DIR, not both")
        run_dir = RunDirectory.open(Path(args.resume))
        if (run_dir.path / SUMMARY_FILE).is_file():
            print(f"run {run_dir.path} has already finished; results in {run_dir.path}")
            return 0
        if run_dir.config.renders_frames:
            default_gl_backend()
        check_components(run_dir.config)  # a config that cannot run (an older reedrl's) is one line
        summary = train(run_dir, resume=True, progress=not args.no_progress, accept_label_loss=args.accept_label_loss)
        _report(run_dir.path, summary)
        return 0
    if not args.task:
        raise ReedrlError("train needs a TASK (see `reedrl tasks`) or --resume RUN_DIR")
    _check_flags_apply(args)
    overrides = dict(parse_override(text) for text in args.overrides)
    options = {name: getattr(args, name) for name in OPTION_KEYS}
    config = configure(args.task, algo=args.algo, aux=args.aux, profile=args.profile, seed=args.seed,
                       overrides=overrides, **options)
    if args.print_config:
        print(config.to_json())
        return 0
    run_dir = new_run(config, Path(args.out), args.name)
    print(f"run directory: {run_dir.path}", flush=True)
    summary = train(run_dir, resume=False, progress=not args.no_progress, remove_on_setup_failure=True)
    _report(run_dir.path, summary)
    return 0


def _check_flags_apply(args: argparse.Namespace) -> None:
    """Refuse flags the run would ignore, naming why (``--algo sac --teacher mistake``)."""
    from reedrl.api import OPTION_KEYS, ignored_options

    ignored = ignored_options(args.algo, {name: getattr(args, name) for name in OPTION_KEYS})
    if ignored:
        flags = ", ".join("--" + flag.replace("_", "-") for flag in ignored)
        raise ReedrlError(
            f"{flags}: --algo {args.algo} trains on the ground-truth reward and learns no reward model, so "
            f"{'these flags' if len(ignored) > 1 else 'this flag'} would do nothing; use --algo "
            f"{'pebble' if args.algo == 'sac' else 'prefppo'}"
        )


def _report(path: Path, summary: dict[str, Any]) -> None:
    print(json.dumps(summary, indent=2, sort_keys=True))
    print(f"results: {path} (eval.csv, episodes.csv, summary.json, tb/)")


def _tasks() -> int:
    from reedrl.envs import list_tasks
    from reedrl.runs.presets import PROFILES, QUERIES_PER_SESSION, TASK_PRESETS

    print("Tasks with paper presets:")
    for name, preset in TASK_PRESETS.items():
        extras = ", ".join(f"{k}={v}" for k, v in preset.items())
        print(f"  {name}" + (f"  ({extras})" if extras else ""))
    print("Feedback amounts (budget/M): " + "; ".join(
        f"{suite}: " + ", ".join(f"{b}/{m}" for b, m in sorted(table.items(), reverse=True))
        for suite, table in QUERIES_PER_SESSION.items()))
    print("Profiles: " + ", ".join(PROFILES))
    print("All tasks (suite defaults apply to those without a preset):")
    for name in list_tasks():
        print(f"  {name}")
    return 0


def _preferences(args: argparse.Namespace) -> int:
    import numpy as np

    from reedrl.data.preferences import PreferenceDataset
    from reedrl.runs.rundir import RunDirectory

    run_dir = RunDirectory.open(Path(args.run_dir))
    if not run_dir.preferences_path.is_file():
        raise RunDirectoryError(f"{run_dir.path} has no preference labels (algo={run_dir.config.algo})")
    dataset = PreferenceDataset.open(run_dir.preferences_path)
    labels = dataset.labels
    print(
        f"{dataset.num_queries} queries, {dataset.num_labelled} labelled "
        f"({int(np.sum(labels == 1.0))} first, {int(np.sum(labels == 0.0))} second, "
        f"{int(np.sum(labels == 0.5))} equal, {int(np.isnan(labels).sum())} skipped)"
    )
    if dataset.frame_shape is not None:
        print("with the frames of every segment step: " + "x".join(str(d) for d in dataset.frame_shape) + " uint8")
    if args.teacher_fit:
        from reedrl.human.cli import teacher_fit_command

        teacher_fit_command(run_dir)
    if args.export:
        from reedrl.human.export import export_log

        export_log(run_dir.path, dataset, Path(args.export), include_gold=args.include_gold)
        print(f"exported: {args.export}")
    return 0


def _report_runs(args: argparse.Namespace) -> int:
    from reedrl.reports.render import write_report
    from reedrl.reports.report import build_report

    if len(args.runs_dir) > 1 and not args.out:
        raise ReedrlError(f"report: --out is required with several RUNS ({len(args.runs_dir)} given)")
    report = build_report([Path(r) for r in args.runs_dir], teacher=args.teacher, strict=args.strict, include_unfinished=args.include_unfinished,
                          from_step=args.from_step, prefppo_reference=args.prefppo_reference,
                          method_names=args.method_names, final_evaluation=args.final_evaluation)
    out = Path(args.out) if args.out else Path(args.runs_dir[0]) / "report"
    write_report(report, out)
    print(f"{len(report.runs)} runs reported: {out / 'report.md'}")
    for note in report.notes:
        print(f"note: {note}")
    return 0


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
    """Our warnings (a budget resolved to what can be spent, labels that teach nothing) as one
    ``reedrl: warning:`` line."""
    if issubclass(category, RunWarning):
        print(f"reedrl: {'note' if issubclass(category, ProfileNote) else 'warning'}: {message}", file=sys.stderr)
    else:
        _default_show_warning(message, category, filename, lineno, file, line)


_default_show_warning = warnings.showwarning


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            return _main(args)
        except BrokenPipeError:
            # The reader closed stdout (``reedrl tasks | head -1``): end quietly, and keep the
            # interpreter's final flush from raising again.
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return EXIT_BROKEN_PIPE
        except OSError as exc:  # a file the user named that cannot be written or read
            where = f": {exc.filename}" if exc.filename else ""
            print(f"reedrl: error: {exc.strerror or exc}{where}", file=sys.stderr)
            return EXIT_IO
        except MemoryError:
            print("reedrl: error: out of memory (lower the sizes of the run: steps/replay_capacity, hidden_units, "
                  "batch sizes)", file=sys.stderr)
            return EXIT_IO


def _main(args: argparse.Namespace) -> int:
    try:
        if args.command == "train":
            return _train(args)
        if args.command == "preferences":
            return _preferences(args)
        if args.command == "report":
            return _report_runs(args)
        if args.command == "label":
            from reedrl.human.cli import label_command

            return label_command(Path(args.run_dir), args.host, args.port, args.token, args.relabel,
                                 Path(args.export) if args.export else None, new_token=args.new_token,
                                 public=args.public_url, invite=args.invite, stats=args.stats,
                                 include_gold=args.include_gold)
        if args.command == "sweep":
            from reedrl.sweeps.runner import sweep_command

            return sweep_command(
                args.spec, out=args.out, backend=args.backend, address=args.address, workers=args.workers,
                threads=args.threads, only=args.only, dry_run=args.dry_run,
            )
        return _tasks()
    except (ReedrlError, RunDirectoryError) as exc:
        print(f"reedrl: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
