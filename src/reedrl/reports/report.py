"""``reedrl report RUNS_DIR``: find finished runs, group them and build the paper's tables.

Everything here is pure (files in, tables out) so it can be tested on synthetic run
directories; :mod:`reedrl.reports.render` writes the tables (Markdown, CSV, LaTeX)
and ``report.md``, :mod:`reedrl.reports.figures` the matplotlib figures.

* Discovery: every folder under RUNS_DIR holding a reedrl ``config.json`` is a run. Runs are
  read from the raw config dict (not :class:`RunConfig`), so runs written by older or newer
  reedrl versions, whose configs have other fields, still report.
* Grouping: a *condition* is (task, feedback, teacher); a *method* is the config's ``label`` or
  a name derived from ``algo``/``aux``/``reward`` (:func:`method_name`); seeds are averaged.
* Reference: the ground-truth runs of the same task and agent, recognised by config, never by
  label: SAC (``algo=sac`` without ``reward_from``) for PEBBLE's methods and reward reuse, PPO
  (``algo=ppo``) for PrefPPO's (``algo=prefppo``; ``prefppo_reference="sac"`` divides them by
  SAC instead). The reference's mean eval-return curve over seeds is the denominator of the
  normalised return (paper Eq. 6, :func:`reedrl.metrics.normalized_return`), computed per seed
  of the learned-reward method at the evaluation steps both curves have.
* Families: PrefPPO's methods (every learned run of the method is ``algo=prefppo``) get their
  own normalised-return table (the paper's PrefPPO appendix tables) and are compared with
  PrefPPO, PEBBLE's with PEBBLE; the other tables hold both, PPO beside SAC.
* Feedback: a learned run is grouped under the feedback it spent (``summary.json``'s
  ``feedback_used``); where its schedule could not spend the configured budget
  (``pebble.feedback``, or the ``pebble.feedback_requested`` a preset lowered it from) a note
  names the budget. Unfinished runs (no summary) keep the configured budget.
* Reward stability (paper App. H.1): per run, the variance of each probe transition's
  predicted reward across reward updates (``reward_probe.csv`` rows), averaged over the probe.
  The BT loss fixes neither the reward's scale nor its shift, so two scale- and shift-free
  measures stand beside it: the same variance after standardising each update's predictions
  (:func:`standardised_probe_variance`) and the rank correlation of consecutive updates'
  predictions (:func:`probe_rank_correlation`).
* Aggregates (rliable, :mod:`reedrl.reports.stats`): per condition and method, the
  IQM and mean of the per-run normalised returns with 95% stratified bootstrap intervals, the
  performance profile, and the probability of improvement over the condition's PEBBLE (over
  its PrefPPO for PrefPPO's methods).
* Reward reuse (paper App. H.2): SAC runs with ``reward_from`` belong to the condition and
  method of their source run (from ``reward_source.json``) and are compared with it.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from functools import reduce
from pathlib import Path
from typing import Any

import numpy as np

from reedrl import registry
from reedrl.errors import ConfigError, ReportError, RunDirectoryError, UnknownNameError
from reedrl.metrics import normalized_return
from reedrl.reports import stats as report_stats
from reedrl.reports.stats import Interval, Profile
from reedrl.runs.files import CONFIG_FILE, EVAL_FILE, PROBE_FILE, SUMMARY_FILE
from reedrl.runs.files import REWARD_SOURCE_FILE as SOURCE_FILE

MARKER_KEY = "reedrl_run"

SD_DDOF = 1
"""Standard deviations over seeds are sample s.d. (ddof=1): the seeds are a sample of runs."""

TEACHER_ORDER = ("oracle", "mistake", "equal", "skip", "myopic", "noisy")
"""Column order of the paper's labeller tables (App. "State-space Normalized Returns")."""

PREFPPO_METHOD_ORDER = (
    "PrefPPO", "PrefPPO + SAF", "PrefPPO + distillation REED", "PrefPPO + contrastive REED", "PrefPPO + RUNE",
)
"""Column order of the derived PrefPPO method names (the paper's PrefPPO tables: base, + Distill, + Contrast)."""
METHOD_ORDER = (
    "PEBBLE", "PEBBLE+SAF", "REED (distillation)", "REED (contrastive)",
    "Image aug. (distillation)", "Image aug. (contrastive)", "PEBBLE+RUNE", "SURF", "MRN", "SURF + RUNE",
    "REED (distillation) + SURF", "REED (contrastive) + SURF", "REED (contrastive) + SURF + RUNE",
    "REED (distillation) + MRN", "REED (contrastive) + MRN", *PREFPPO_METHOD_ORDER,
)
"""Column order of the derived method names (the paper's: base, +SAF, +Distill, +Contrast),
PEBBLE's then PrefPPO's; other names (labels) follow, alphabetically."""

PIXELS_SUFFIX = " [pixels]"
REFERENCE_METHOD = "SAC"
PPO_REFERENCE_METHOD = "PPO"
REFERENCE_ALGOS = {"sac": REFERENCE_METHOD, "ppo": PPO_REFERENCE_METHOD}
"""The ground-truth algorithms a normalised return can divide by, and their method names."""
PREFPPO_REFERENCES = ("ppo", "sac")
"""``build_report(prefppo_reference=...)``: PrefPPO's methods are normalised by PPO (the same
agent, the paper's PrefPPO tables; the default) or by SAC (as PEBBLE's)."""

# Config fields allowed to differ between the seeds of one method (anything else is noted).
_FREE_FIELDS = ("seed", "device", "threads", "label", "reward_from")
# Per algorithm, the fields its loop never reads, so presets may leave different values there:
# SAC (reference and reuse) has no preference schedule nor reward model of its own; SAC-based
# runs never read the PPO sections, nor PPO-based ones SAC's; algo=ppo reads prefppo.* but for
# the preference phase (reedrl.algorithms.config.PrefPPOConfig)...
_UNREAD_PREFIXES = {
    "sac": ("pebble.", "reward.", "reed.", "aux", "rune.", "ppo.", "prefppo."),
    "pebble": ("ppo.", "prefppo."),
    "ppo": ("sac.", "pebble.", "reward.", "reed.", "aux", "rune.", "prefppo.unsup_steps", "prefppo.relabel_rollout"),
    "prefppo": ("sac.",),
}
# ...but for these: the SAC loop acts uniformly at random for its first num_seed_steps steps
# and only then starts updating (reedrl.algorithms.pebble), whatever the algo.
_READ_FIELDS = {"sac": ("pebble.num_seed_steps",)}


# --------------------------------------------------------------------------- runs
@dataclass
class Run:
    """One run directory as the report sees it. Curves are ``(T,)`` arrays sorted by step."""

    path: Path
    name: str
    """The path relative to RUNS_DIR (how notes name the run)."""
    config: dict[str, Any]
    task: str
    seed: int
    kind: str
    """``reference`` (SAC or PPO on the ground truth), ``learned`` (PEBBLE, PrefPPO and friends)
    or ``reuse``."""
    method: str
    feedback: int | None
    teacher: str | None
    source_method: str | None
    """Reuse runs: the method whose frozen reward they train on."""
    finished: bool
    steps: np.ndarray
    returns: np.ndarray
    success: np.ndarray
    probe_variance: float | None = None
    """Reward stability of a learned run (None without a usable ``reward_probe.csv``)."""
    probe_standardised_variance: float | None = None
    """The same after standardising each update's predictions (:func:`standardised_probe_variance`)."""
    probe_rank_correlation: float | None = None
    """Mean Spearman correlation of consecutive updates' predictions (:func:`probe_rank_correlation`)."""
    configured_feedback: int | None = None
    """The configured budget (``pebble.feedback``, or ``pebble.feedback_requested`` where a preset
    lowered it to what the schedule can spend; a reuse run's source's) when it differs from
    :attr:`feedback`, the feedback spent (``summary.json``); None when they are the same."""
    source_path: str | None = None
    """Reuse runs: where the source run was (its folder when the reuse run was made)."""
    git_commit: str | None = None
    """The reedrl commit the run was created with (config.json)."""
    wall_time_s: float | None = None
    """Seconds the run took, over all its sittings (summary.json)."""
    device: str | None = None

    @property
    def condition(self) -> tuple[str, int | None, str | None]:
        return (self.task, self.feedback, self.teacher)

    @property
    def is_metaworld(self) -> bool:
        return self.task.startswith("metaworld/")

    @property
    def algo(self) -> str:
        """The config's ``algo``: ``sac``, ``pebble``, ``ppo`` or ``prefppo``."""
        return str(self.config.get("algo"))


class _Skip(Exception):
    """A run that cannot be used; the message says why (it goes into the report's notes)."""


def method_name(config: dict[str, Any], source_config: dict[str, Any] | None = None) -> str:
    """The method a run belongs to: the config's ``label`` when set, else derived.

    ``sac`` -> "SAC"; ``sac`` with ``reward_from`` -> "SAC (reused <source method>)" (the source
    run's config is ``source_config``); ``pebble`` -> "PEBBLE", "PEBBLE+SAF" (``reward.network``
    saf without aux), "REED (distillation|contrastive)", "Image aug. (distillation|contrastive)";
    the RUNE bonus (``bonus=rune``) appends "+RUNE", a reward model on pixels (``reward.obs``)
    " [pixels]". A reward trainer other than PEBBLE's (``reward_trainer`` surf/mrn) names the
    run "SURF"/"MRN" (``+ SAF`` for the SAF net), or follows REED after " + ", and then RUNE
    follows after " + " too: "SURF + RUNE", "REED (contrastive) + SURF + RUNE". ``ppo`` -> "PPO"; ``prefppo`` -> "PrefPPO", "PrefPPO + SAF", "PrefPPO +
    distillation REED", "PrefPPO + contrastive REED" (the paper's PrefPPO tables), the RUNE
    bonus appending " + RUNE" ("PrefPPO + RUNE").
    """
    label = config.get("label") or ""
    if label:
        return str(label)
    algo = config.get("algo")
    if algo == "sac":
        if config.get("reward_from") is None:
            return REFERENCE_METHOD
        source = method_name(source_config) if source_config is not None else "?"
        return f"SAC (reused {source})"
    if algo == "ppo":
        return PPO_REFERENCE_METHOD
    reward = config.get("reward") or {}
    aux = config.get("aux", "none")
    if algo == "prefppo":
        return _prefppo_method_name(config, reward, aux)
    trainer = _report_part("reward_trainer", config.get("reward_trainer", "bt")) or None  # older configs: none
    network = _report_part("reward_network", reward.get("network", "base"))
    bonus = config.get("bonus", "none")  # configs older than RUNE have no "bonus"
    if trainer is not None:
        parts = [_aux_part(aux) if aux != "none" else trainer]
        if aux != "none":
            parts.append(trainer)
        elif network:
            parts.append(network)
        if bonus != "none":
            parts.append(_report_part("bonus", bonus))
        name = " + ".join(parts)
        return name + PIXELS_SUFFIX if reward.get("obs") == "pixels" else name
    if aux != "none":
        name = _aux_part(aux)
    else:
        name = f"PEBBLE+{network}" if network else "PEBBLE"
    if bonus != "none":
        name += f"+{_report_part('bonus', bonus)}"
    if reward.get("obs") == "pixels":
        name += PIXELS_SUFFIX
    return name


def _report_part(kind: str, name: str, prefppo: bool = False) -> str:
    """``name``'s part in derived method names: its registered ``report_name`` (PrefPPO's own
    where the paper's PrefPPO tables differ; empty adds nothing), or, for a name the registry
    does not hold (a plugin not installed here), the name itself."""
    method = registry.methods(kind).get(name)
    if method is None:
        return str(name)
    return (method.prefppo_report_name or method.report_name) if prefppo else method.report_name


def _aux_part(aux: str) -> str:
    return _report_part("aux", aux) if aux in registry.methods("aux") and _report_part("aux", aux) else f"PEBBLE+{aux}"


def _prefppo_method_name(config: dict[str, Any], reward: dict[str, Any], aux: str) -> str:
    """PrefPPO's names: "PrefPPO" and each addition after " + ", as the paper's PrefPPO tables."""
    parts = ["PrefPPO"]
    if aux != "none":
        parts.append(_report_part("aux", aux, prefppo=True) or str(aux))
    elif network := _report_part("reward_network", reward.get("network", "base")):
        parts.append(network)
    if trainer := _report_part("reward_trainer", config.get("reward_trainer", "bt")):
        parts.append(trainer)
    if config.get("bonus", "none") != "none":
        parts.append(_report_part("bonus", config["bonus"]))
    name = " + ".join(parts)
    # prefppo refuses pixel rewards today; a config from a reedrl that allows them still names itself
    return name + PIXELS_SUFFIX if reward.get("obs") == "pixels" else name


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise _Skip(f"{path.name} is unreadable ({exc})") from None


def _is_run_config(path: Path) -> bool:
    try:
        meta = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return False
    return isinstance(meta, dict) and MARKER_KEY in meta and isinstance(meta.get("config"), dict)


def find_run_dirs(root: Path) -> list[Path]:
    """Folders under ``root`` (itself included) with a reedrl ``config.json``, sorted.

    A run's own subfolders (checkpoints, TensorBoard) are not searched.
    """
    found = []
    for folder, subdirs, files in os.walk(root):
        if CONFIG_FILE in files and _is_run_config(Path(folder) / CONFIG_FILE):
            found.append(Path(folder))
            subdirs.clear()
        subdirs.sort()
    return sorted(found)


def read_eval(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``eval.csv`` -> ``steps (T,)``, ``eval_return (T,)``, ``success_rate (T,)`` sorted by step.

    A step logged twice keeps its last row (the newer evaluation).
    """
    rows: dict[int, tuple[float, float]] = {}
    try:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                success = row.get("success_rate", "")
                rows[int(float(row["step"]))] = (float(row["eval_return"]), float(success) if success not in ("", None) else math.nan)
    except FileNotFoundError:
        raise _Skip(f"no {EVAL_FILE}") from None
    except (OSError, KeyError, ValueError) as exc:
        raise _Skip(f"{EVAL_FILE} is unreadable ({exc!r})") from None
    if not rows:
        raise _Skip(f"no evaluations in {EVAL_FILE}")
    steps = np.array(sorted(rows), dtype=np.int64)
    returns = np.array([rows[s][0] for s in steps], dtype=np.float64)
    success = np.array([rows[s][1] for s in steps], dtype=np.float64)
    return steps, returns, success


def read_probe(path: Path) -> np.ndarray:
    """``reward_probe.csv`` -> predicted rewards ``(U, P)``: U reward updates x P probe transitions."""
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            return np.zeros((0, 0))
        columns = [i for i, name in enumerate(header) if name.startswith("r") and name[1:].isdigit()]
        values = [[float(row[i]) for i in columns] for row in reader if row]
    return np.array(values, dtype=np.float64).reshape(len(values), len(columns))


def probe_variance(predictions: np.ndarray) -> float:
    """Reward stability of one run (paper App. H.1): the variance of each probe transition's
    predicted reward across reward updates, averaged over the transitions.

    ``predictions``: ``(U, P)``, U >= 2 reward updates x P >= 1 probe transitions.
    """
    predictions = _check_probe(predictions, "probe_variance")
    # ddof=0: the variance over all of the run's updates (they are the population, not a sample)
    return float(np.var(predictions, axis=0).mean())


def _check_probe(predictions: np.ndarray, name: str, min_transitions: int = 1) -> np.ndarray:
    predictions = np.asarray(predictions, dtype=np.float64)
    if predictions.ndim != 2 or predictions.shape[0] < 2 or predictions.shape[1] < min_transitions:
        raise ConfigError(
            f"{name} needs (updates >= 2, transitions >= {min_transitions}) predictions, got shape {predictions.shape}"
        )
    return predictions


def _standardise_rows(values: np.ndarray, name: str) -> np.ndarray:
    """Each row (update) to zero mean and unit s.d. (ddof=0) over its columns (transitions)."""
    sd = values.std(axis=1, keepdims=True)
    constant = np.flatnonzero(sd[:, 0] == 0)
    if constant.size:
        raise ConfigError(f"{name}: the predictions of update(s) {constant.tolist()} are constant over the probe")
    return (values - values.mean(axis=1, keepdims=True)) / sd


def standardised_probe_variance(predictions: np.ndarray) -> float:
    """Reward stability free of the reward's scale and shift: each update's predictions are
    standardised over the probe transitions (zero mean, unit s.d.), then, as in
    :func:`probe_variance`, each transition's variance across updates is averaged over them.

    Unchanged when an update's predictions are multiplied by a positive number or shifted,
    which the Bradley-Terry loss leaves free. It is ``1 - mean_p(zbar_p^2)`` (``zbar_p``: the
    transition's mean standardised prediction), so it lies in [0, 1]: 0 when every update
    orders and spaces the probe alike, near 1 when consecutive updates are unrelated.
    ``predictions``: ``(U, P)``, U >= 2 updates x P >= 2 transitions, no update constant.
    """
    name = "standardised_probe_variance"
    standardised = _standardise_rows(_check_probe(predictions, name, min_transitions=2), name)
    return float(np.var(standardised, axis=0).mean())


def probe_rank_correlation(predictions: np.ndarray) -> float:
    """Reward stability as agreement of order: the Spearman rank correlation between
    consecutive updates' predictions on the probe transitions, averaged over the U - 1 pairs.
    1: every update ranks the probe alike; higher is more stable. Free of any increasing
    transformation of an update's predictions (its scale and shift included).

    ``predictions``: ``(U, P)``, U >= 2 updates x P >= 2 transitions, no update constant;
    tied predictions get their average rank (as ``scipy.stats.spearmanr``).
    """
    from scipy.stats import rankdata

    name = "probe_rank_correlation"
    predictions = _check_probe(predictions, name, min_transitions=2)
    ranks = _standardise_rows(rankdata(predictions, axis=1), name)
    # Pearson correlation of standardised ranks = the mean of their products
    return float((ranks[1:] * ranks[:-1]).mean(axis=1).mean())


def load_run(path: Path, name: str, method_names: str = "label") -> Run:
    """Read one run directory, named ``name`` in the report (raises ``_Skip`` with the reason
    when it cannot be used); ``method_names``: see :data:`METHOD_NAMES`."""
    meta = _read_json(path / CONFIG_FILE)
    config = meta["config"]
    named = _named_by(config, method_names)
    task, algo = config.get("task"), config.get("algo")
    if not isinstance(task, str) or algo not in ("sac", "pebble", "ppo", "prefppo"):
        raise _Skip(f"config.json has no usable task/algo (task={task!r}, algo={algo!r})")
    pebble = config.get("pebble") or {}
    source_method = source_path = None
    feedback, teacher = pebble.get("feedback"), pebble.get("teacher")
    if algo == "ppo" or (algo == "sac" and config.get("reward_from") is None):
        kind, feedback, teacher = "reference", None, None
        method = method_name(named)
    elif algo == "sac":
        kind = "reuse"
        source_meta = _source_meta(path, config["reward_from"])
        source = source_meta["config"]
        source_pebble = source.get("pebble") or {}
        feedback, teacher = source_pebble.get("feedback"), source_pebble.get("teacher")
        named_source = _named_by(source, method_names)
        source_method = method_name(named_source)
        method = method_name(named, named_source)
        source_path = str(source_meta.get("path") or config["reward_from"])
    else:
        kind = "learned"
        method = method_name(named)
    steps, returns, success = read_eval(path / EVAL_FILE)
    summary = _read_json(path / SUMMARY_FILE) if (path / SUMMARY_FILE).is_file() else {}
    configured = None
    if kind == "learned" and feedback is not None:
        # Grouped under the feedback spent, which is what the run learned from; the budget
        # (the paper's amount a preset resolved down, feedback_requested, when there is one)
        # goes into a note. Without a summary the run keeps its configured budget.
        used = summary.get("feedback_used")
        if isinstance(used, int | float) and not isinstance(used, bool):
            feedback = int(used)
        budget = int(pebble.get("feedback_requested") or pebble["feedback"])
        configured = budget if budget != int(feedback) else None
    run = Run(
        path=path, name=name, config=config, task=task,
        seed=int(config.get("seed", 0)), kind=kind, method=method,
        feedback=int(feedback) if feedback is not None else None, teacher=teacher, source_method=source_method,
        finished=(path / SUMMARY_FILE).is_file(), steps=steps, returns=returns, success=success,
        git_commit=meta.get("git_commit"), wall_time_s=summary.get("wall_time_s"), device=summary.get("device"),
        configured_feedback=configured, source_path=source_path,
    )
    return run


def _source_meta(path: Path, reward_from: str) -> dict[str, Any]:
    """The source run's config.json content of a reuse run: its ``reward_source.json`` copy,
    else the source directory itself when it is still there."""
    for candidate in (path / SOURCE_FILE, Path(reward_from) / CONFIG_FILE):
        if candidate.is_file():
            meta = _read_json(candidate)
            if isinstance(meta, dict) and isinstance(meta.get("config"), dict):
                return meta
    raise _Skip(f"reward-reuse run without {SOURCE_FILE} (and its source {reward_from} is not readable)")


METHOD_NAMES = ("derived", "label")
"""How runs are named (``reedrl report --method-names``): ``label`` (default) uses a run's
``label`` when it has one (a sweep labels each run with its method key, e.g.
``reed-contrastive-surf-rune``), else the name :func:`method_name` derives from the config;
``derived`` always derives it ("REED (contrastive) + SURF + RUNE"), and where runs with
different labels derive the same name (two MRN variants) each keeps its label in brackets
("MRN [mrn-fast]") so distinct methods are never pooled."""


def _unlabelled(config: dict[str, Any]) -> dict[str, Any]:
    return {**config, "label": ""}


def _named_by(config: dict[str, Any], method_names: str) -> dict[str, Any]:
    """The config :func:`method_name` should read under ``method_names``."""
    return config if method_names == "label" else _unlabelled(config)


def as_roots(roots: Path | str | Sequence[Path | str]) -> tuple[Path, ...]:
    """``roots`` (one folder or run directory, or several) as a tuple of paths."""
    return (Path(roots),) if isinstance(roots, str | os.PathLike) else tuple(Path(r) for r in roots)


def discover_runs(
    roots: Path | Sequence[Path], include_unfinished: bool = False, method_names: str = "label"
) -> tuple[list[Run], list[str]]:
    """All usable runs under ``roots`` (folders searched recursively, or run directories
    themselves; several are reported together) and notes on those skipped (and why). A run is
    named by its path relative to the root with one root, else by its path as given; one
    reached through two roots counts once. ``method_names``: see :data:`METHOD_NAMES`."""
    if method_names not in METHOD_NAMES:
        raise UnknownNameError("method naming", method_names, METHOD_NAMES)
    roots = as_roots(roots)
    if not roots:
        raise RunDirectoryError("nothing to report: no runs folder given")
    found: dict[str, tuple[Path, Path]] = {}  # realpath -> (run directory, its root)
    for root in roots:
        if not root.is_dir():
            raise RunDirectoryError(f"cannot report {root}: no such directory")
        paths = find_run_dirs(root)
        if not paths:
            raise RunDirectoryError(f"no reedrl runs under {root} (no folder with a reedrl {CONFIG_FILE})")
        for path in paths:
            found.setdefault(os.path.realpath(path), (path, root))
    runs: list[Run] = []
    skipped: dict[str, list[str]] = defaultdict(list)
    for path, root in found.values():
        if len(roots) > 1:
            name = str(path)
        else:
            name = path.name if path == root else str(path.relative_to(root))
        try:
            run = load_run(path, name, method_names)
        except _Skip as reason:
            skipped[str(reason)].append(name)
            continue
        if not run.finished and not include_unfinished:
            skipped[f"unfinished (no {SUMMARY_FILE}; --include-unfinished reports them)"].append(name)
            continue
        runs.append(run)
    if method_names == "derived":
        labels: dict[str, set[str]] = defaultdict(set)
        for run in runs:
            labels[run.method].add(run.config.get("label") or "")
        for run in runs:
            if len(labels[run.method]) > 1 and run.config.get("label"):
                run.method = f"{run.method} [{run.config['label']}]"
    _reuse_feedback_of_sources(runs, roots)
    runs, duplicates = _drop_duplicate_seeds(runs)
    for name, first in duplicates:
        skipped[f"same method, condition and seed as an earlier run ({first})"].append(name)
    notes = [f"skipped {len(names)} run(s), {reason}: {', '.join(names)}" for reason, names in skipped.items()]
    if not runs:
        raise RunDirectoryError(f"no usable reedrl runs under {', '.join(map(str, roots))}: " + "; ".join(notes))
    unfinished = [r.name for r in runs if not r.finished]
    if unfinished:
        notes.append(f"included {len(unfinished)} unfinished run(s) (--include-unfinished): {', '.join(unfinished)}")
    notes.extend(_feedback_notes(runs))
    _load_probes(runs, notes)
    notes.extend(_config_differences(runs))
    return runs, notes


def _reuse_feedback_of_sources(runs: list[Run], roots: Sequence[Path]) -> None:
    """A reuse run whose source run is among ``runs`` takes the feedback its source is grouped
    under, so that both stay in one condition when the source spent less than its budget."""
    by_path: dict[str, Run] = {}
    for run in runs:
        if run.kind == "learned":
            by_path[os.path.realpath(run.path)] = run
    for run in runs:
        if run.kind != "reuse" or run.source_path is None:
            continue
        candidates = [Path(run.source_path)]
        if not candidates[0].is_absolute():
            candidates += [root / run.source_path for root in roots]  # as the reuse config named it, relative
        source = next((by_path[p] for p in map(os.path.realpath, candidates) if p in by_path), None)
        if source is not None:
            run.feedback, run.configured_feedback = source.feedback, source.configured_feedback


def _feedback_notes(runs: list[Run]) -> list[str]:
    """One note per (task, teacher, budget, spent) whose runs are grouped under what they spent."""
    groups: dict[tuple, list[Run]] = defaultdict(list)
    for run in runs:
        if run.configured_feedback is not None:
            groups[(run.task, run.teacher, run.configured_feedback, run.feedback)].append(run)
    notes = []
    for (task, teacher, configured, used), members in sorted(groups.items(), key=lambda kv: (task_key(kv[0][0]), *kv[0][1:])):
        methods = _ordered((r.method for r in members), METHOD_ORDER)
        notes.append(
            f"feedback: {task}, {teacher} teacher: configured {format_feedback(configured)}, "
            f"{format_feedback(used)} spent: grouped under {format_feedback(used)} "
            f"({len(members)} run(s) of {', '.join(methods)})"
        )
    return notes


def _drop_duplicate_seeds(runs: list[Run]) -> tuple[list[Run], list[tuple[str, str]]]:
    """Keep one run per (condition, method, seed): a copy of a run would count twice."""
    first: dict[tuple, Run] = {}
    kept, duplicates = [], []
    for run in runs:
        key = (run.condition, run.method, run.kind, run.seed)
        if key in first:
            duplicates.append((run.name, first[key].name))
        else:
            first[key] = run
            kept.append(run)
    return kept, duplicates


def _load_probes(runs: list[Run], notes: list[str]) -> None:
    missing, short, unstandardisable = [], [], []
    for run in runs:
        if run.kind != "learned":
            continue
        path = run.path / PROBE_FILE
        if not path.is_file():
            missing.append(run.name)
            continue
        try:
            predictions = read_probe(path)
        except (OSError, ValueError, IndexError) as exc:
            notes.append(f"stability: {run.name}/{PROBE_FILE} is unreadable ({exc!r}); run left out of the stability figure")
            continue
        if predictions.shape[0] < 2 or predictions.shape[1] < 1:
            short.append(run.name)
            continue
        run.probe_variance = probe_variance(predictions)
        try:
            run.probe_standardised_variance = standardised_probe_variance(predictions)
            run.probe_rank_correlation = probe_rank_correlation(predictions)
        except ConfigError:
            unstandardisable.append(run.name)
    if missing:
        notes.append(f"stability: {len(missing)} learned-reward run(s) without {PROBE_FILE} left out: {', '.join(missing)}")
    if short:
        notes.append(f"stability: {len(short)} run(s) with fewer than two reward updates in {PROBE_FILE} left out: {', '.join(short)}")
    if unstandardisable:
        notes.append(
            f"stability: {len(unstandardisable)} run(s) with fewer than two probe transitions or an update whose predictions "
            f"are constant over the probe: no standardised variance or rank correlation: {', '.join(unstandardisable)}"
        )


def _flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict) and value:
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = json.dumps(value, sort_keys=True)
    return flat


def _config_differences(runs: list[Run]) -> list[str]:
    """Notes on the seeds of one method whose configs differ beyond the seed (merged anyway)."""
    groups: dict[tuple, list[Run]] = defaultdict(list)
    for run in runs:
        groups[(run.condition, run.method, run.kind)].append(run)
    notes = []
    for (condition, method, _kind), members in groups.items():
        flats = [_flatten(r.config) for r in members]
        keys = set().union(*flats)
        # seeds of one method share the algo but for a label given to two algos: then every
        # field is compared, since one of them reads it
        algos = {r.algo for r in members}
        algo = next(iter(algos)) if len(algos) == 1 else None
        unread, read = _UNREAD_PREFIXES.get(algo or "", ()), _READ_FIELDS.get(algo or "", ())
        compared = [
            key for key in keys
            if key not in _FREE_FIELDS and not (key.startswith(unread) and key not in read)
        ]
        # A field that some configs lack was added by a later reedrl: listed apart when the
        # configs that have it agree, since the older runs used whatever that version did.
        differing, absent = [], []
        for key in sorted(compared):
            values = {f[key] for f in flats if key in f}
            if len(values) > 1:
                differing.append(key)
            elif any(key not in f for f in flats):
                absent.append(key)
        where = f"{method} on {describe_condition(condition)}"
        if differing:
            notes.append(f"{where}: its seeds' configs differ in {', '.join(differing)} (averaged together anyway)")
        if absent:
            notes.append(f"{where}: fields absent from the configs of {sum(not all(k in f for k in absent) for f in flats)} "
                         f"seed(s), written by an earlier reedrl, and equal in the others: {', '.join(absent)}")
    return notes


# --------------------------------------------------------------------------- numbers
@dataclass(frozen=True)
class Cell:
    """Mean and s.d. over seeds (``values``, one per seed). ``summary`` cells (the Mean row)
    show only their mean; a NaN mean is a cell that cannot be computed ("n/a").

    ``interval`` cells (the aggregate tables) hold a point estimate in ``mean`` and its 95%
    confidence interval in ``low``/``high`` (NaN: no interval, e.g. a single seed)."""

    mean: float
    sd: float
    n: int
    values: tuple[float, ...] = ()
    summary: bool = False
    low: float = math.nan
    high: float = math.nan
    interval: bool = False

    @classmethod
    def of(cls, values: Sequence[float]) -> Cell:
        array = np.asarray(values, dtype=np.float64)
        sd = float(np.std(array, ddof=SD_DDOF)) if array.size > SD_DDOF else math.nan
        return cls(float(array.mean()), sd, int(array.size), tuple(float(v) for v in array))

    @classmethod
    def unavailable(cls, n: int, interval: bool = False) -> Cell:
        return cls(math.nan, math.nan, n, interval=interval)

    @classmethod
    def estimate(cls, interval: Interval, n: int) -> Cell:
        """An interval cell from a bootstrap estimate over ``n`` runs."""
        return cls(interval.estimate, math.nan, n, low=interval.low, high=interval.high, interval=True)

    @property
    def available(self) -> bool:
        return not math.isnan(self.mean)

    def text(self, number_format: str = ".2f") -> str:
        if not self.available:
            return "n/a"
        mean = format(self.mean, number_format)
        if self.interval:
            if math.isnan(self.low) or math.isnan(self.high):
                return f"{mean} [n/a]"
            return f"{mean} [{format(self.low, number_format)}, {format(self.high, number_format)}]"
        if self.summary:
            return mean
        sd = format(self.sd, number_format) if not math.isnan(self.sd) else "-"
        return f"{mean} ({sd})"


@dataclass(frozen=True)
class Curve:
    """Mean and s.d. over ``n`` seeds of a metric at ``steps``: three ``(T,)`` arrays."""

    steps: np.ndarray
    mean: np.ndarray
    sd: np.ndarray
    n: int


def mean_curve(runs: Sequence[Run], metric: str = "returns") -> Curve:
    """Mean (and s.d.) over ``runs`` of ``metric`` (``returns`` or ``success``) at the
    evaluation steps every run has."""
    steps = reduce(np.intersect1d, [run.steps for run in runs])
    values = np.stack([getattr(run, metric)[np.isin(run.steps, steps)] for run in runs])
    sd = values.std(axis=0, ddof=SD_DDOF) if len(runs) > SD_DDOF else np.zeros(len(steps))
    return Curve(steps, values.mean(axis=0), sd, len(runs))


def describe_condition(condition: tuple[str, int | None, str | None]) -> str:
    task, feedback, teacher = condition
    if feedback is None:
        return task
    return f"{task}, feedback {format_feedback(feedback)}, {teacher} teacher"


def format_feedback(feedback: int | None) -> str:
    """500 -> "500", 2500 -> "2.5k", 10000 -> "10k" (the paper's spelling)."""
    if feedback is None:
        return "-"
    return f"{feedback / 1000:g}k" if feedback >= 1000 else str(feedback)


def missing_reference_note(task: str, reference: str = REFERENCE_METHOD) -> str:
    """The note on a task without its ``reference`` (SAC or PPO) runs on the ground truth."""
    if reference == REFERENCE_METHOD:
        return f"no ground-truth SAC runs for task {task}: normalised returns for {task} cannot be computed"
    return (
        f"no ground-truth {reference} runs for task {task}: normalised returns of the PrefPPO methods for {task} "
        "cannot be computed"
    )


MISSING_REFERENCE_PREFIX = "no ground-truth "
"""How every :func:`missing_reference_note` begins (report.md lists them first)."""


def reference_algo(run: Run, prefppo_reference: str = "ppo") -> str:
    """The ground-truth algorithm (``sac``/``ppo``) whose runs normalise ``run``: PPO, the same
    agent, for PrefPPO (unless ``prefppo_reference`` is ``sac``), SAC for everything else (PEBBLE's
    methods, and the reuse runs, whose policy is SAC's)."""
    return prefppo_reference if run.algo == "prefppo" else "sac"


def prefppo_methods(runs: Iterable[Run]) -> set[str]:
    """The learned methods of PrefPPO's family: those whose runs are all ``algo=prefppo``."""
    algos: dict[str, set[str]] = defaultdict(set)
    for run in runs:
        if run.kind == "learned":
            algos[run.method].add(run.algo)
    return {method for method, found in algos.items() if found == {"prefppo"}}


def _mixed_family_notes(runs: list[Run]) -> list[str]:
    """A label given to PEBBLE and PrefPPO runs alike: one method of two agents (reported with
    PEBBLE's methods, each run normalised by its own agent's reference)."""
    algos: dict[str, set[str]] = defaultdict(set)
    for run in runs:
        if run.kind == "learned":
            algos[run.method].add(run.algo)
    return [
        f"{method}: its runs are PEBBLE and PrefPPO runs (one label, two agents); reported with PEBBLE's methods"
        for method, found in sorted(algos.items()) if len(found) > 1
    ]


def _ordered(names: Iterable[str], order: Sequence[str]) -> list[str]:
    def key(name: str) -> tuple:
        pixels = name.endswith(PIXELS_SUFFIX)
        base = name.removesuffix(PIXELS_SUFFIX)
        return (pixels, order.index(base) if base in order else len(order), base)

    return sorted(set(names), key=key)


def task_key(task: str) -> tuple:
    """Sort key of task names: DMC, then MetaWorld, then the rest, alphabetically within each."""
    suite = task.split("/", 1)[0]
    suites = ("dmc", "metaworld", "toy")
    return (suites.index(suite) if suite in suites else len(suites), task)


def _row_key(condition: tuple) -> tuple:
    task, feedback = condition[0], condition[1]
    return (task_key(task), -(feedback or 0), *condition[2:])


# --------------------------------------------------------------------------- tables
@dataclass
class Table:
    """A table in the paper's layout: rows keyed by ``row_fields`` values, one column per
    ``columns`` entry (named by ``column_field`` in the CSV). ``fixed`` are CSV columns with one
    value for the whole table (e.g. the teacher of the main table)."""

    title: str
    row_fields: tuple[str, ...]
    column_field: str
    rows: list[tuple] = field(default_factory=list)
    columns: list[str] = field(default_factory=list)
    cells: dict[tuple[tuple, str], Cell] = field(default_factory=dict)
    bold: set[tuple[tuple, str]] = field(default_factory=set)
    fixed: dict[str, str] = field(default_factory=dict)
    number_format: str = ".2f"
    caption: str = ""
    intervals: bool = False
    """Cells are point estimates with confidence intervals (the CSV has estimate, ci_low, ci_high)."""

    def cell(self, row: tuple, column: str) -> Cell | None:
        return self.cells.get((row, column))

    def text(self, row: tuple, column: str) -> str:
        """A cell as printed (no bold): "0.50 (0.10)", "n/a", or "-" for an empty cell."""
        cell = self.cells.get((row, column))
        return cell.text(self.number_format) if cell is not None else "-"

    def mark_best(self, row_groups: Iterable[list[tuple[tuple, str]]], highest: bool = True) -> None:
        """Bold the best available cell of each group; cells equal to it as printed tie.
        A group with a single value has nothing to compare and gets no bold."""
        for group in row_groups:
            cells = [(key, self.cells[key]) for key in group if key in self.cells and self.cells[key].available]
            if len(cells) < 2:
                continue
            best = (max if highest else min)(cell.mean for _, cell in cells)
            shown = format(best, self.number_format)
            self.bold.update(key for key, cell in cells if format(cell.mean, self.number_format) == shown)


def _learned_scores(
    runs: list[Run], references: dict[str, dict[str, Curve]], problems: list[str], from_step: int = 0,
    prefppo_reference: str = "ppo", final_evaluation: bool = False,
) -> dict[tuple, Cell]:
    """Normalised return Cell per (task, feedback, teacher, method) of learned and reuse runs,
    over the evaluation steps >= ``from_step`` that the run and its reference share (with
    ``final_evaluation``: the last of them only, the run's final return over the reference's).
    ``references``: per ground-truth algo (``sac``, ``ppo``), its mean curve per task; each run
    is divided by its :func:`reference_algo`'s (a run without one is left out: noted already)."""
    groups: dict[tuple, list[Run]] = defaultdict(list)
    for run in runs:
        if run.kind != "reference":
            groups[(*run.condition, run.method)].append(run)
    scores = {}
    for key, members in groups.items():
        values = []
        for run in members:
            algo = reference_algo(run, prefppo_reference)
            reference = references.get(algo, {}).get(run.task)
            if reference is None:
                continue
            common, run_index, ref_index = np.intersect1d(run.steps, reference.steps, return_indices=True)
            late = common >= from_step
            if final_evaluation and late.any():
                late = common == common[late].max()
            common, run_index, ref_index = common[late], run_index[late], ref_index[late]
            if common.size == 0:
                problems.append(
                    f"{run.name}: no evaluation step in common with the {REFERENCE_ALGOS[algo]} reference of {run.task} "
                    f"(run steps {_span(run.steps)}, reference steps {_span(reference.steps)}); left out"
                )
                continue
            try:
                values.append(normalized_return(run.returns[run_index], reference.mean[ref_index]))
            except ConfigError as exc:
                bad = common[(reference.mean[ref_index] == 0) | ~np.isfinite(reference.mean[ref_index])]
                where = f" (reference of {run.task} zero or non-finite at steps {bad.tolist()})" if bad.size else ""
                problems.append(f"{run.name}: {exc}{where}; left out")
        scores[key] = Cell.of(values) if values else Cell.unavailable(len(members))
    return scores


def _span(steps: np.ndarray) -> str:
    return f"{steps[0]}..{steps[-1]}" if steps.size else "none in common between its seeds"


def main_table(
    scores: dict[tuple, Cell], teacher: str | None, exclude: Iterable[str] = (), from_step: int = 0,
    include: Iterable[str] | None = None, reference: str = REFERENCE_METHOD, title: str = "Normalised returns",
    final_evaluation: bool = False,
) -> Table:
    """Paper Table 1: rows (task, feedback), one column per learned-reward method (but those in
    ``exclude``: the reuse runs, PrefPPO's methods; only those in ``include`` when given: the
    PrefPPO table), best in bold, and a Mean row over the rows (for the methods with a value in
    every row). ``reference`` names the normalising method in the caption."""
    exclude = set(exclude)
    included = None if include is None else set(include)
    keys = [k for k in scores if k[2] == teacher and k[3] not in exclude and (included is None or k[3] in included)]
    table = Table(
        title=title, row_fields=("task", "feedback"), column_field="method",
        fixed={"teacher": teacher or ""},
        caption=(
            f"Mean (s.d.) over seeds of the normalised return (paper Eq. 6) with the {teacher} teacher, "
            f"relative to {reference} on the ground-truth reward of the same task"
            + (f", over the evaluation steps from {from_step}" if from_step else "")
            + (", at each run's final evaluation (its last step in common with the reference)" if final_evaluation else "")
            + ". The best result of each row is in bold."
        ),
    )
    table.rows = sorted({(k[0], k[1]) for k in keys}, key=_row_key)
    table.columns = _ordered((k[3] for k in keys), METHOD_ORDER)
    for k in keys:
        table.cells[((k[0], k[1]), k[3])] = scores[k]
    means = {}
    for column in table.columns:
        row_cells = [table.cells.get((row, column)) for row in table.rows]
        if row_cells and all(c is not None and c.available for c in row_cells):
            means[column] = Cell(float(np.mean([c.mean for c in row_cells])), math.nan, len(row_cells), summary=True)
    groups = [[(row, column) for column in table.columns] for row in table.rows]
    if means and len(table.rows) > 1:
        mean_row = ("Mean", None)
        table.rows.append(mean_row)
        for column, cell in means.items():
            table.cells[(mean_row, column)] = cell
        groups.append([(mean_row, column) for column in table.columns])
    table.mark_best(groups)
    return table


def final_return_table(runs: list[Run], teacher: str | None) -> Table:
    """Mean (s.d.) over seeds of the last evaluation's return, rows (task, feedback), one column
    per method with SAC (and PPO, PrefPPO's reference) on the ground truth in every row of its
    task, SAC then PPO first. Unlike Eq. 6 it does not divide by the reference at early steps,
    where short runs' SAC returns are near zero."""
    groups: dict[tuple, list[float]] = defaultdict(list)
    ppo = False
    for run in runs:
        if run.returns.size and (run.kind == "reference" or (run.kind == "learned" and run.teacher == teacher)):
            groups[(run.task, run.feedback, run.method)].append(float(run.returns[-1]))
            ppo |= run.kind == "reference" and run.algo == "ppo"
    trained = (
        "SAC and PPO (PrefPPO's reference) are trained on the ground-truth reward (the same runs in every row of their task)"
        if ppo else "SAC is trained on the ground-truth reward (the same runs in every row of its task)"
    )
    table = Table(
        title="Final returns", row_fields=("task", "feedback"), column_field="method", fixed={"teacher": teacher or ""},
        number_format=".0f",
        caption=(
            f"Mean (s.d.) over seeds of the ground-truth return at the last evaluation, {teacher} teacher; {trained}. "
            "The best of each row is in bold."
        ),
    )
    learned_rows = {(task, feedback) for task, feedback, _ in groups if feedback is not None}
    reference_tasks = {task for task, feedback, _ in groups if feedback is None}
    table.rows = sorted(learned_rows | {(t, None) for t in reference_tasks if not any(r[0] == t for r in learned_rows)}, key=_row_key)
    reference_methods = _ordered({m for _, f, m in groups if f is None}, tuple(REFERENCE_ALGOS.values()))
    table.columns = reference_methods + _ordered({m for _, f, m in groups if f is not None}, METHOD_ORDER)
    for (task, feedback, method), values in groups.items():
        rows = [r for r in table.rows if r[0] == task] if feedback is None else [(task, feedback)]
        for row in rows:
            table.cells[(row, method)] = Cell.of(values)
    table.mark_best([[(row, c) for c in table.columns] for row in table.rows])
    return table


def teacher_table(
    scores: dict[tuple, Cell], teachers: list[str], exclude: Iterable[str] = (), apart: Iterable[str] = ()
) -> Table:
    """The paper's labeller comparison (App. "State-space Normalized Returns"): rows (task,
    feedback, method), one column per teacher and their Mean; the best method of each
    (task, feedback) block and teacher is in bold. Methods in ``exclude`` are left out; those in
    ``apart`` (PrefPPO's, normalised by another reference) are bolded among themselves."""
    exclude, apart = set(exclude), set(apart)
    keys = [k for k in scores if k[2] is not None and k[3] not in exclude]
    table = Table(
        title="Normalised returns per teacher", row_fields=("task", "feedback", "method"), column_field="teacher",
        caption=(
            "Mean (s.d.) over seeds of the normalised return per synthetic teacher; Mean is the mean over "
            "the teachers (for methods with a value for every teacher). Best method per teacher in bold."
        ),
    )
    methods = _ordered((k[3] for k in keys), METHOD_ORDER)
    table.rows = sorted({(k[0], k[1], k[3]) for k in keys}, key=lambda r: (_row_key(r[:2]), methods.index(r[2])))
    table.columns = [*teachers, "Mean"]
    for task, feedback, teacher, method in keys:
        table.cells[((task, feedback, method), teacher)] = scores[(task, feedback, teacher, method)]
    for row in table.rows:
        cells = [table.cells.get((row, t)) for t in teachers]
        if all(c is not None and c.available for c in cells):
            table.cells[(row, "Mean")] = Cell(float(np.mean([c.mean for c in cells])), math.nan, len(cells), summary=True)
    blocks: dict[tuple, list[tuple]] = defaultdict(list)
    for row in table.rows:
        blocks[(*row[:2], row[2] in apart)].append(row)
    table.mark_best([(row, column) for row in rows] for rows in blocks.values() for column in table.columns)
    return table


STABILITY_METRICS = (
    ("variance (paper)", "probe_variance", False),
    ("standardised variance", "probe_standardised_variance", False),
    ("rank correlation", "probe_rank_correlation", True),
)
"""The stability table's rows per condition: (label, Run attribute, higher is more stable)."""


def stability_table(runs: list[Run]) -> Table | None:
    """Reward stability: mean (s.d.) over seeds of each per-run measure of
    :data:`STABILITY_METRICS`; rows (task, feedback, teacher, metric), method columns; the most
    stable of each row in bold (lowest variance, highest rank correlation)."""
    groups: dict[tuple, list[float]] = defaultdict(list)
    for run in runs:
        for label, attribute, _ in STABILITY_METRICS:
            value = getattr(run, attribute)
            if value is not None:
                groups[(*run.condition, label, run.method)].append(value)
    if not groups:
        return None
    table = Table(
        title="Reward stability", row_fields=("task", "feedback", "teacher", "metric"), column_field="method",
        number_format=".3g",
        caption=(
            "Per run, over the reward updates (reward_probe.csv: each update's predictions on a fixed probe of "
            "transitions): variance (paper), each probe transition's variance across updates averaged over the probe "
            "(paper App. H.1; it grows with the reward's scale, which the preference loss leaves free); standardised "
            "variance, the same after standardising each update's predictions over the probe (0 to 1); rank "
            "correlation, the Spearman correlation of consecutive updates' predictions averaged over the pairs. "
            "Mean (s.d.) over seeds; the most stable in bold (lowest variance, highest correlation)."
        ),
    )
    order = [label for label, _, _ in STABILITY_METRICS]
    table.rows = sorted({k[:4] for k in groups}, key=lambda r: (_row_key(r[:2]), _teacher_key(r[2]), order.index(r[3])))
    table.columns = _ordered((k[4] for k in groups), METHOD_ORDER)
    for key, values in groups.items():
        table.cells[(key[:4], key[4])] = Cell.of(values)
    for label, _, higher in STABILITY_METRICS:
        table.mark_best([[(row, c) for c in table.columns] for row in table.rows if row[3] == label], highest=higher)
    return table


BASELINE_METHOD = "PEBBLE"
PREFPPO_BASELINE_METHOD = "PrefPPO"
BASELINES = {"pebble": BASELINE_METHOD, "prefppo": PREFPPO_BASELINE_METHOD}
"""Per family (the learned runs' ``algo``), the method the probability of improvement compares with."""


CONTROL_METHOD = "PEBBLE+SAF"
"""The architecture control: PEBBLE on the SAF reward network (REED's) without an auxiliary task.
The methods on the SAF network get a second improvement row against it, which separates their
effect from the network's."""


def baseline_methods(runs: list[Run], family: str = "pebble", name: str | None = None) -> dict[tuple, str]:
    """Per condition, the method the probability of improvement of ``family``'s methods
    (``pebble``, ``prefppo``) compares with: the one named ``name`` (default: the family's
    baseline, PEBBLE or PrefPPO), else the only labelled method whose derived name is ``name``
    (for PEBBLE: no auxiliary task, base reward network on state, no bonus). A condition with
    none, or several, has no baseline."""
    name = BASELINES[family] if name is None else name
    found: dict[tuple, set[str]] = defaultdict(set)
    for run in runs:
        if run.kind == "learned" and run.algo == family and method_name(_unlabelled(run.config)) == name:
            found[run.condition].add(run.method)
    out = {}
    for condition, methods in found.items():
        if name in methods:
            out[condition] = name
        elif len(methods) == 1:
            out[condition] = next(iter(methods))
    return out


def saf_network_methods(runs: list[Run]) -> set[str]:
    """PEBBLE's methods whose reward model is the SAF network (REED, the image-aug ablation,
    PEBBLE + SAF itself): those :data:`CONTROL_METHOD` is the architecture control of."""
    return {
        run.method for run in runs
        if run.kind == "learned" and run.algo == "pebble" and (run.config.get("reward") or {}).get("network") == "saf"
    }


@dataclass
class Aggregates:
    """The rliable statistics of the per-run normalised returns, per condition and method."""

    estimates: Table
    """IQM and mean with 95% intervals: rows (task, feedback, teacher, statistic)."""
    improvement: Table
    """P(method > baseline) with 95% intervals: rows (task, feedback, teacher, baseline), a
    PEBBLE row with PEBBLE's methods, a PEBBLE+SAF row with the methods on the SAF network
    (where the condition has PEBBLE+SAF runs) and a PrefPPO row with PrefPPO's."""
    profiles: dict[tuple, dict[str, Profile]]
    """Per condition, each method's performance profile."""
    without_baseline: list[tuple] = field(default_factory=list)
    """(task, feedback, teacher, baseline name): conditions whose PEBBLE (PrefPPO) methods have no,
    or no single, PEBBLE (PrefPPO) method to compare with: no improvement row for them."""
    control_rows: list[tuple] = field(default_factory=list)
    """The rows of ``improvement`` against the architecture control (:data:`CONTROL_METHOD`)."""


def aggregate_tables(
    scores: dict[tuple, Cell], runs: list[Run], exclude: Iterable[str] = (), prefppo_reference: str = "ppo"
) -> Aggregates | None:
    """IQM and mean with stratified bootstrap intervals, performance profiles and the
    probability of improvement over the condition's baseline (:func:`baseline_methods`: PEBBLE
    for PEBBLE's methods, PrefPPO for PrefPPO's, :func:`prefppo_methods`), from the per-seed
    normalised returns in ``scores`` (their ``values``). Methods in ``exclude`` (the reuse runs)
    are left out; so are cells without values (no reference). ``prefppo_reference`` (what
    PrefPPO's scores were divided by) goes into the captions."""
    exclude = set(exclude)
    prefppo = prefppo_methods(runs)
    per_condition: dict[tuple, dict[str, np.ndarray]] = defaultdict(dict)
    for (task, feedback, teacher, method), cell in scores.items():
        if method not in exclude and cell.values:
            per_condition[(task, feedback, teacher)][method] = np.asarray(cell.values, dtype=np.float64)
    if not per_condition:
        return None
    conditions = sorted(per_condition, key=lambda c: (_row_key(c[:2]), _teacher_key(c[2])))
    columns = _ordered((m for methods in per_condition.values() for m in methods), METHOD_ORDER)
    reps, profile_reps = report_stats.BOOTSTRAP_REPS, report_stats.PROFILE_REPS
    has_prefppo = any(m in prefppo for m in columns)
    normalised = (
        f" PrefPPO's methods are normalised by {REFERENCE_ALGOS[prefppo_reference]} on the ground truth, PEBBLE's by SAC."
        if has_prefppo else ""
    )
    estimates = Table(
        title="Aggregate normalised returns", row_fields=("task", "feedback", "teacher", "statistic"),
        column_field="method", intervals=True,
        caption=(
            "Interquartile mean (IQM: the mean of the middle 50% of the runs) and mean of the per-run normalised "
            f"returns (paper Eq. 6) with 95% stratified bootstrap confidence intervals ({reps} resamples of the seeds, "
            f"percentile method; rliable, Agarwal et al. 2021). [n/a]: a single seed.{normalised}"
        ),
    )
    baseline_text = "(PEBBLE; PrefPPO for PrefPPO's methods)" if has_prefppo else "(PEBBLE)"
    improvement = Table(
        title="Probability of improvement", row_fields=("task", "feedback", "teacher", "baseline"),
        column_field="method", intervals=True,
        caption=(
            f"Probability that a run of the method has a higher normalised return than a run of the baseline {baseline_text} "
            f"of the same condition, with its 95% bootstrap confidence interval ({reps} resamples of each method's seeds; "
            "rliable). 0.5: no difference by rank; an interval containing 0.5 cannot tell the two apart. n/a: the "
            "baseline itself, or fewer than two seeds."
        ),
    )
    estimates.columns = improvement.columns = columns
    baselines = {family: baseline_methods(runs, family) for family in BASELINES}
    controls, saf_methods = baseline_methods(runs, "pebble", CONTROL_METHOD), saf_network_methods(runs)
    profiles: dict[tuple, dict[str, Profile]] = {}
    without_baseline: list[tuple] = []
    control_rows: list[tuple] = []
    for condition in conditions:
        methods = per_condition[condition]
        for statistic in ("IQM", "Mean"):
            estimates.rows.append((*condition, statistic))
        taus = report_stats.profile_taus(list(methods.values()))
        profiles[condition] = {}
        for method in _ordered(methods, METHOD_ORDER):
            values = methods[method]
            key = (*condition, method)
            for statistic, interval in report_stats.interval_estimates(values, key, reps).items():
                estimates.cells[((*condition, statistic), method)] = Cell.estimate(interval, values.size)
            profiles[condition][method] = report_stats.performance_profile(values, taus, key, profile_reps)
        for family, name in BASELINES.items():
            # each family against its own baseline: their scores have different references
            members = {m: v for m, v in methods.items() if (m in prefppo) == (family == "prefppo")}
            if not members:
                continue
            baseline = baselines[family].get(condition)
            if baseline is None or baseline not in members:
                without_baseline.append((*condition, name))
                continue
            compared = [(baseline, members)]
            control = controls.get(condition) if family == "pebble" else None
            if control in members:
                compared.append((control, {m: v for m, v in members.items() if m in saf_methods}))
                control_rows.append((*condition, control))
            for against, methods_compared in compared:
                row = (*condition, against)
                improvement.rows.append(row)
                for method, values in methods_compared.items():
                    if method == against or values.size < 2 or members[against].size < 2:
                        improvement.cells[(row, method)] = Cell.unavailable(values.size, interval=True)
                        continue
                    key = (*condition, method, against)
                    interval = report_stats.probability_of_improvement(values, members[against], key, reps)
                    improvement.cells[(row, method)] = Cell.estimate(interval, values.size)
    if control_rows:
        improvement.caption += (
            f" The methods on the SAF reward network are also compared with {CONTROL_METHOD} (that network without an "
            "auxiliary task), which separates their effect from the network's."
        )
    return Aggregates(estimates, improvement, profiles, without_baseline, control_rows)


def reuse_table(scores: dict[tuple, Cell], runs: list[Run]) -> Table | None:
    """Reward reuse (paper App. H.2): per source method, the normalised return of the jointly
    trained policy and of SAC trained from scratch on the frozen reward."""
    reuse = {(*r.condition, r.source_method): r.method for r in runs if r.kind == "reuse"}
    if not reuse:
        return None
    table = Table(
        title="Reward reuse", row_fields=("task", "feedback", "teacher", "reward"), column_field="policy",
        caption=(
            "Normalised return, mean (s.d.) over seeds, of the policy learned jointly with the reward (Joint) and of "
            "SAC trained from scratch on the frozen learned reward (Reused)."
        ),
    )
    table.rows = sorted(reuse, key=lambda r: (_row_key(r[:2]), _teacher_key(r[2]), r[3]))
    table.columns = ["Joint", "Reused"]
    for row, method in reuse.items():
        task, feedback, teacher, source = row
        if (task, feedback, teacher, source) in scores:
            table.cells[(row, "Joint")] = scores[(task, feedback, teacher, source)]
        table.cells[(row, "Reused")] = scores[(task, feedback, teacher, method)]
    table.mark_best([[(row, c) for c in table.columns] for row in table.rows])
    return table


def _teacher_key(teacher: str | None) -> tuple:
    if teacher in TEACHER_ORDER:
        return (0, TEACHER_ORDER.index(teacher), "")
    return (1, 0, teacher or "")


# --------------------------------------------------------------------------- the report
@dataclass
class Report:
    """Everything ``reedrl report`` writes, as data."""

    roots: tuple[Path, ...]
    """The folders (or run directories) reported, as given."""
    runs: list[Run]
    notes: list[str]
    teacher: str | None
    """The teacher of the main table and the learning curves."""
    teachers: list[str]
    references: dict[str, Curve]
    """Per task, the mean curve of SAC on the ground truth."""
    missing_references: list[str]
    """Tasks whose runs are normalised by SAC but have no SAC runs."""
    scores: dict[tuple, Cell]
    """Normalised return per (task, feedback, teacher, method)."""
    main: Table
    """The normalised returns of PEBBLE's methods (all but PrefPPO's)."""
    final: Table
    by_teacher: Table | None
    stability: Table | None
    reuse: Table | None
    aggregates: Aggregates | None = None
    """The rliable statistics (None without normalised returns)."""
    ppo_references: dict[str, Curve] = field(default_factory=dict)
    """Per task, the mean curve of PPO on the ground truth (PrefPPO's reference)."""
    missing_ppo_references: list[str] = field(default_factory=list)
    """Tasks with PrefPPO runs normalised by PPO but no PPO runs."""
    main_prefppo: Table | None = None
    """The normalised returns of PrefPPO's methods (None without PrefPPO runs)."""
    prefppo_reference: str = "ppo"
    """What PrefPPO's methods are normalised by: ``ppo`` or ``sac``."""

    def method_names(self) -> list[str]:
        """Every method but the reference, in the tables' column order (reuse methods last)."""
        learned = _ordered((r.method for r in self.runs if r.kind == "learned"), METHOD_ORDER)
        return learned + sorted({r.method for r in self.runs if r.kind == "reuse"} - set(learned))

    def runs_where(self, **criteria: Any) -> list[Run]:
        return [r for r in self.runs if all(getattr(r, k) == v for k, v in criteria.items())]

    def learning_curves(self) -> dict[tuple[str, int | None], list[tuple[str, Curve]]]:
        """Per (task, feedback) panel of the main teacher: (method, curve) lines, SAC first,
        then PPO where the panel has PrefPPO's methods.

        MetaWorld panels hold success rates, the others eval returns. A task with only
        ground-truth runs has one panel, ``(task, None)``, with SAC and PPO.
        """
        panels: dict[tuple, list[tuple[str, Curve]]] = {}
        learned = [r for r in self.runs if r.kind == "learned" and r.teacher == self.teacher]
        keys = {(r.task, r.feedback) for r in learned}
        reference_tasks = {*self.references, *self.ppo_references}
        keys |= {(task, None) for task in reference_tasks if not any(k[0] == task for k in keys)}
        for task, feedback in sorted(keys, key=_row_key):
            metric = "success" if task.startswith("metaworld/") else "returns"
            lines = []
            here = [r for r in learned if r.task == task and r.feedback == feedback]
            for algo in REFERENCE_ALGOS:
                # PPO is PrefPPO's reference: drawn beside PrefPPO runs (or alone), SAC as ever
                if algo == "ppo" and here and not any(r.algo == "prefppo" for r in here):
                    continue
                reference = self.runs_where(task=task, kind="reference", algo=algo)
                if reference:
                    lines.append((reference[0].method, mean_curve(reference, metric)))
            for method in _ordered((r.method for r in here), METHOD_ORDER):
                lines.append((method, mean_curve([r for r in here if r.method == method], metric)))
            panels[(task, feedback)] = lines
        return panels

    def reuse_curves(self) -> dict[tuple, list[tuple[str, Curve]]]:
        """Per (task, feedback, teacher) with reuse runs: SAC, each joint source method and its reuse."""
        panels: dict[tuple, list[tuple[str, Curve]]] = {}
        reuse = [r for r in self.runs if r.kind == "reuse"]
        for condition in sorted({r.condition for r in reuse}, key=lambda c: (_row_key(c[:2]), _teacher_key(c[2]))):
            task = condition[0]
            metric = "success" if task.startswith("metaworld/") else "returns"
            lines = []
            reference = self.runs_where(task=task, kind="reference", algo="sac")  # reuse trains SAC
            if reference:
                lines.append((reference[0].method, mean_curve(reference, metric)))
            here = [r for r in reuse if r.condition == condition]
            for source in sorted({r.source_method for r in here}):
                joint = [r for r in self.runs if r.kind == "learned" and r.condition == condition and r.method == source]
                if joint:
                    lines.append((f"{source} (joint)", mean_curve(joint, metric)))
                reused = [r for r in here if r.source_method == source]
                lines.append((reused[0].method, mean_curve(reused, metric)))
            panels[condition] = lines
        return panels


def build_report(
    roots: Path | Sequence[Path], teacher: str | None = None, strict: bool = False, include_unfinished: bool = False, from_step: int = 0,
    prefppo_reference: str = "ppo", method_names: str = "label", final_evaluation: bool = False,
) -> Report:
    """Discover the runs under ``roots`` (one folder or several, or run directories:
    :func:`discover_runs`) and compute every table.

    ``method_names``: ``label`` (default) or ``derived`` (:data:`METHOD_NAMES`).

    ``teacher``: the main table's teacher (default: oracle when present, else the most common).
    ``strict``: a missing reference or a run that cannot be normalised raises ReportError
    instead of being noted. ``prefppo_reference``: ``ppo`` (default) normalises PrefPPO's methods
    by PPO on the ground truth of the same task, ``sac`` by SAC (PEBBLE's are always by SAC).
    ``final_evaluation``: every normalised return (tables, aggregates, probability of
    improvement) is taken at each run's last evaluation in common with its reference instead of
    over the curve (Eq. 6): a statistic of the final returns.
    """
    if final_evaluation and from_step:
        raise ConfigError("--final-evaluation and --from-step: give one (the final evaluation is a single step)")
    if prefppo_reference not in PREFPPO_REFERENCES:
        raise UnknownNameError("PrefPPO reference", prefppo_reference, PREFPPO_REFERENCES)
    roots = as_roots(roots)
    runs, notes = discover_runs(roots, include_unfinished, method_names)
    curves = {
        algo: {task: mean_curve(ref) for task, ref in _by(runs, "task", kind="reference", algo=algo).items()}
        for algo in REFERENCE_ALGOS
    }
    references, ppo_references = curves["sac"], curves["ppo"]
    missing: dict[str, list[str]] = {}
    problems = []
    for algo, name in REFERENCE_ALGOS.items():
        normalised_tasks = {r.task for r in runs if r.kind != "reference" and reference_algo(r, prefppo_reference) == algo}
        missing[algo] = [task for task in sorted(normalised_tasks, key=task_key) if task not in curves[algo]]
        problems += [missing_reference_note(task, name) for task in missing[algo]]
    scores = _learned_scores(runs, curves, problems, from_step, prefppo_reference, final_evaluation)
    if strict and problems:
        raise ReportError("; ".join(problems))
    notes = problems + notes + _mixed_family_notes(runs)

    teacher_counts = Counter(r.teacher for r in runs if r.kind == "learned")
    teachers = sorted(teacher_counts, key=_teacher_key)
    if teacher is None:
        teacher = "oracle" if "oracle" in teacher_counts else (teacher_counts.most_common(1)[0][0] if teacher_counts else None)
    elif teacher not in teacher_counts:
        raise UnknownNameError("teacher (among the runs)", teacher, [t for t in teachers if t is not None])
    if not teacher_counts:
        ground_truth = " and ".join(name for algo, name in REFERENCE_ALGOS.items() if curves[algo]) or "SAC"
        notes.append(f"no learned-reward runs: only the ground-truth {ground_truth} curves are reported")
    reused = {r.method for r in runs if r.kind == "reuse"}
    for algo, name in REFERENCE_ALGOS.items():
        for task, curve in curves[algo].items():
            if curve.steps.size == 0:
                notes.append(f"the {name} reference runs of {task} have no evaluation step in common")
    aggregates = aggregate_tables(scores, runs, reused, prefppo_reference)
    for *condition, baseline in aggregates.without_baseline if aggregates is not None else []:
        notes.append(f"probability of improvement: no single {baseline} method on {describe_condition(tuple(condition))} to compare with")
    prefppo = prefppo_methods(runs)
    main_prefppo = None
    if prefppo:
        main_prefppo = main_table(scores, teacher, reused, from_step, include=prefppo,
                                  reference=REFERENCE_ALGOS[prefppo_reference], title="Normalised returns of PrefPPO",
                                  final_evaluation=final_evaluation)
    return Report(
        roots=roots, runs=runs, notes=notes, teacher=teacher, teachers=teachers, references=references,
        missing_references=missing["sac"], scores=scores, main=main_table(scores, teacher, reused | prefppo, from_step,
                                                                              final_evaluation=final_evaluation),
        final=final_return_table(runs, teacher),
        by_teacher=teacher_table(scores, teachers, reused, apart=prefppo) if len(teachers) > 1 else None,
        stability=stability_table(runs), reuse=reuse_table(scores, runs),
        aggregates=aggregates, ppo_references=ppo_references, missing_ppo_references=missing["ppo"],
        main_prefppo=main_prefppo, prefppo_reference=prefppo_reference,
    )


def _by(runs: list[Run], attribute: str, **criteria: Any) -> dict[Any, list[Run]]:
    groups: dict[Any, list[Run]] = defaultdict(list)
    for run in runs:
        if all(getattr(run, k) == v for k, v in criteria.items()):
            groups[getattr(run, attribute)].append(run)
    return dict(groups)
