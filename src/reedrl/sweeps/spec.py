"""Sweep specs: a YAML grid of tasks x methods x seeds (x feedback, teacher, any config key)
expanded into runs with deterministic run directories. Pure: nothing here starts a run.

The spec (``reedrl sweep SPEC.yaml``)::

    name: cpu-mini                 # required; used in messages
    out: runs/cpu-mini             # parent folder of the run directories (default runs/NAME;
                                   # relative to the working directory; CLI --out overrides)
    profile: paper                 # optional, default paper
    base:                          # optional dotted overrides applied to every run (as --set)
      steps: 50000
      sac.hidden_units: 256
    methods:                       # required: method name -> {algo, aux, reward_net, overrides, reward_from}
      sac: {algo: sac}
      pebble: {algo: pebble}
      reed-contrastive: {algo: pebble, aux: reed-contrastive, overrides: {reed.epochs: 5}}
      pebble-reuse: {reward_from: pebble}   # SAC on pebble's frozen final reward (algo sac)
    grid:                          # the axes; task, method and seed are required
      task: [walker-walk]
      method: [sac, pebble, reed-contrastive, pebble-reuse]
      feedback: [50, 200]          # optional: pebble.feedback (M follows the paper's table)
      teacher: [oracle]            # optional: pebble.teacher
      seed: [0, 1, 2]
      sac.actor_lr: [1e-3, 3e-4]   # any other axis is a dotted config key (part of the run name)

``grid`` may also be a list of such mappings (e.g. one per suite, whose feedback amounts
differ): the sweep is their union, each expanded in turn, a run listed twice kept once.

Every combination of the axes is one run, in the order the axes are written (the last axis
varies fastest). ``feedback`` and ``teacher`` mean nothing to SAC on the ground-truth reward,
so methods with ``algo: sac`` (and no ``reward_from``) ignore them and their duplicates are
dropped. A ``reward_from: M`` method is SAC trained on the frozen learned reward of the run of
method ``M`` (which must be in ``grid.method`` and have ``algo: pebble``) with the same task,
feedback, teacher, seed and extra axes; it keeps the feedback and teacher axes (its config
records them as ``pebble.feedback``/``pebble.teacher``, the reward's budget and teacher) and
runs only after its source has finished.

Each run's directory is ``OUT/<task>/<method>[-fb<feedback>][-<teacher>][-<key>=<value>...]-s<seed>``,
e.g. ``runs/cpu-mini/walker-walk/pebble-fb50-oracle-s0``; ``<task>`` is the canonical task name
without its suite (``walker-walk``, ``button-press-v3``); extra axes appear sorted by key.
A run is ``python -m reedrl train TASK --algo ... --set KEY=VALUE ...`` with the base
overrides, then the method's, then the axes' values, ``label=<method>`` and ``threads=T``.
Values are read as YAML and, as with ``--set``, strings such as ``1e-3`` are floats.

The whole spec is checked before anything runs: unknown keys, methods, axes, tasks and config
keys raise :class:`~reedrl.errors.ConfigError` naming the key and the valid ones, and every
run's config is resolved (so a bad value fails here, naming the run). A run directory that
already holds a different config is a :class:`~reedrl.errors.RunDirectoryError`.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import re
import statistics
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from reedrl import registry
from reedrl.envs import canonical_task_name
from reedrl.errors import ConfigError, ReedrlError, RunDirectoryError
from reedrl.runs.config import (
    FREE_MAPPINGS,
    PREFERENCE_ALGORITHMS,
    RunConfig,
    parse_override,
)
from reedrl.runs.files import SUMMARY_FILE
from reedrl.runs.presets import PROFILES, resolve_config
from reedrl.runs.rundir import CONFIG_FILE, RunDirectory

SPEC_KEYS = ("name", "out", "profile", "base", "methods", "grid")
METHOD_KEYS = ("algo", "aux", "reward_net", "overrides", "reward_from")
NAMED_AXES = ("task", "method", "feedback", "teacher", "seed")
REQUIRED_AXES = ("task", "method", "seed")
AXIS_KEYS = {"feedback": "pebble.feedback", "teacher": "pebble.teacher"}
"""Named axes that set a config key, and the key."""
SWEEP_KEYS = ("task", "algo", "aux", "seed", "label", "threads", "reward_from")
"""Config keys the sweep itself sets; base and method overrides may not."""
LOG_DIR = ".sweep-logs"
"""Folder under OUT with one log per run (stdout and stderr of every attempt, appended)."""
RUN_STATES = ("done", "resumable", "new")

_NAME_PART = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+=-]*$")


@dataclass(frozen=True)
class MethodSpec:
    """One entry of ``methods``: how a method's runs are configured."""

    name: str
    algo: str
    aux: str = "none"
    reward_net: str | None = None
    """``reward.network`` (None: the algorithm's default; REED implies saf)."""
    overrides: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """Dotted config overrides for this method's runs (after ``base``)."""
    reward_from: str | None = None
    """Reward reuse: the method whose run (same task, feedback, teacher, seed) provides the reward."""

    @property
    def uses_feedback(self) -> bool:
        """Whether the feedback and teacher axes apply (they do not to SAC or PPO on ground truth)."""
        return self.algo in PREFERENCE_ALGORITHMS or self.reward_from is not None


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see the module docstring for the format)."""

    name: str
    out: str | None
    profile: str
    base: Mapping[str, Any]
    methods: Mapping[str, MethodSpec]
    grids: tuple[Mapping[str, tuple[Any, ...]], ...]
    """Each grid: axis name -> its values, in the spec's order (one grid unless ``grid`` is a list)."""

    @classmethod
    def load(cls, path: str | Path) -> SweepSpec:
        """Read and validate a YAML spec file."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"cannot read sweep spec {path}: {exc.strerror or exc}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"sweep spec {path} is not a text file (expected YAML)") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:  # its message spans lines: the problem and where, on one
            raise ConfigError(f"sweep spec {path} is not valid YAML: {' '.join(str(exc).split())}") from None
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: Any) -> SweepSpec:
        """Validate a parsed spec; errors name the key and the valid ones."""
        data = _mapping(data, "the sweep spec")
        _check_keys(data, SPEC_KEYS, "sweep spec key")
        for key in ("name", "methods", "grid"):
            if key not in data:
                raise ConfigError(f"sweep spec needs {key!r} (keys: {', '.join(SPEC_KEYS)})")
        name = data["name"]
        if not isinstance(name, str) or not name.strip():
            raise ConfigError(f"sweep spec name must be a non-empty string, got {name!r}")
        out = data.get("out")
        if out is not None and not isinstance(out, str):
            raise ConfigError(f"sweep spec out must be a folder path, got {out!r}")
        profile = data.get("profile", "paper")
        if profile not in PROFILES:
            raise ConfigError(f"unknown profile {profile!r}; valid choices: {', '.join(PROFILES)}")
        base = _overrides(data.get("base") or {}, "base")
        methods = {
            method: _method(method, value)
            for method, value in _mapping(data["methods"], "methods").items()
        }
        if not methods:
            raise ConfigError("sweep spec methods is empty; define at least one method")
        raw_grids = data["grid"] if isinstance(data["grid"], list) else [data["grid"]]
        if not raw_grids:
            raise ConfigError("sweep spec grid is an empty list; give at least one grid")
        grids = tuple(_indexed_grid(g, i, len(raw_grids), methods) for i, g in enumerate(raw_grids))
        spec = cls(name=name, out=out, profile=profile, base=base, methods=methods, grids=grids)
        spec._check_consistency()
        return spec

    def _check_consistency(self) -> None:
        axis_keys = {AXIS_KEYS[a] for grid in self.grids for a in AXIS_KEYS if a in grid} | set(self.extra_axes)
        for where, overrides in [("base", self.base)] + [
            (f"methods.{m.name}.overrides", m.overrides) for m in self.methods.values()
        ]:
            for key in overrides:
                if key in SWEEP_KEYS:
                    raise ConfigError(f"{where}: {key} is set by the sweep (keys it sets: {', '.join(SWEEP_KEYS)})")
                if key in axis_keys:
                    raise ConfigError(f"{where}: {key} is also a grid axis; set it in one place")
        for grid in self.grids:
            self._check_reward_sources(set(grid["method"]))

    def _check_reward_sources(self, selected: set[str]) -> None:
        for method in self.methods.values():
            if method.reward_from is None:
                continue
            source = self.methods.get(method.reward_from)
            if source is None:
                raise ConfigError(
                    f"methods.{method.name}.reward_from: unknown method {method.reward_from!r}; "
                    f"valid choices: {', '.join(self.methods)}"
                )
            if source.algo != "pebble":
                raise ConfigError(
                    f"methods.{method.name}.reward_from: {source.name} has algo {source.algo}; "
                    "reward reuse needs a method that learns a reward (algo pebble)"
                )
            if method.name in selected and source.name not in selected:
                raise ConfigError(
                    f"methods.{method.name}.reward_from: {source.name} is not in grid.method; add it "
                    "so its runs exist (finished ones are skipped)"
                )

    @property
    def extra_axes(self) -> tuple[str, ...]:
        """The grids' dotted config-key axes, in spec order."""
        return tuple(dict.fromkeys(axis for grid in self.grids for axis in grid if axis not in NAMED_AXES))


@dataclass(frozen=True)
class SweepRun:
    """One expanded run: its name, directory, resolved config and ``reedrl`` arguments."""

    name: str
    """Path of the run directory relative to OUT, e.g. ``walker-walk/pebble-fb50-oracle-s0``."""
    directory: Path
    """Absolute run directory."""
    method: str
    config: RunConfig
    train_args: tuple[str, ...]
    """Arguments after ``python -m reedrl`` that start the run: ``("train", TASK, ...)``."""
    depends_on: str | None = None
    """Name of the run whose learned reward this run reuses (it must finish first)."""

    @property
    def resume_args(self) -> tuple[str, ...]:
        """Arguments after ``python -m reedrl`` that continue the run from its checkpoint."""
        return ("train", "--resume", str(self.directory), "--no-progress")


def expand(spec: SweepSpec, out: str | Path | None = None, threads: int = 1) -> list[SweepRun]:
    """Every run of ``spec`` (deterministic order and names), configs resolved and checked.

    ``out`` overrides ``spec.out`` (default ``runs/<name>``); run directories are absolute.
    ``threads`` is each run's ``threads`` (torch intra-op threads).
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ConfigError(f"threads must be a positive integer, got {threads!r}")
    root = sweep_out(spec, out)
    tasks = {}
    for task in (task for grid in spec.grids for task in grid["task"]):
        try:
            tasks[task] = canonical_task_name(task)
        except ReedrlError as exc:
            raise ConfigError(f"grid.task: {exc}") from None
    runs: list[SweepRun] = []
    seen: set[str] = set()
    checked: set[str] = set()
    points = (
        dict(zip(grid, values, strict=True)) for grid in spec.grids for values in itertools.product(*grid.values())
    )
    for point in points:
        method = spec.methods[point["method"]]
        if not method.uses_feedback:
            for axis in AXIS_KEYS:
                point.pop(axis, None)
        name = run_name(tasks[point["task"]], method.name, point)
        if name in seen:  # a SAC method repeated over the feedback/teacher axes, or a run in two grids
            continue
        seen.add(name)
        runs.append(_build_run(spec, method, tasks[point["task"]], point, root, name, threads, checked))
    return runs


def run_name(task: str, method: str, point: Mapping[str, Any]) -> str:
    """``dmc/walker-walk``, ``pebble``, {feedback: 50, teacher: oracle, seed: 0, ...} ->
    ``walker-walk/pebble-fb50-oracle-s0``."""
    parts = [method]
    if "feedback" in point:
        parts.append(f"fb{point['feedback']}")
    if "teacher" in point:
        parts.append(str(point["teacher"]))
    for key in sorted(k for k in point if k not in NAMED_AXES):
        parts.append(f"{key}={format_value(point[key])}")
    parts.append(f"s{point['seed']}")
    for part in parts:
        if not _NAME_PART.match(part):
            raise ConfigError(
                f"grid value {part!r} cannot be part of a run directory name "
                "(use letters, digits and . _ + = -)"
            )
    return f"{task.split('/', 1)[1]}/{'-'.join(parts)}"


def format_value(value: Any) -> str:
    """A value as ``--set`` reads it back: ``0.001``, ``true``, ``null``, ``oracle``, ``{beta: 2}``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, (int, float, str)):
        return str(value) if not isinstance(value, float) else repr(value)
    return json.dumps(value, sort_keys=True)


def _build_run(
    spec: SweepSpec, method: MethodSpec, task: str, point: dict[str, Any], root: Path, name: str,
    threads: int, checked: set[str],
) -> SweepRun:
    directory = root / name
    sets: list[tuple[str, Any]] = [*spec.base.items(), *method.overrides.items()]
    if method.reward_net is not None:
        sets.append(("reward.network", method.reward_net))
    sets += [(AXIS_KEYS[axis], point[axis]) for axis in AXIS_KEYS if axis in point]
    sets += [(key, point[key]) for key in sorted(k for k in point if k not in NAMED_AXES)]
    depends_on = None
    if method.reward_from is not None:
        source = spec.methods[method.reward_from]
        depends_on = run_name(task, source.name, point)
        sets.append(("reward_from", str(root / depends_on)))
    sets += [("label", method.name), ("threads", threads)]
    texts = [_set_text(key, value) for key, value in sets]
    args = [
        "train", task, "--algo", method.algo, "--aux", method.aux, "--profile", spec.profile,
        "--seed", str(point["seed"]), "--out", str(directory.parent), "--name", directory.name, "--no-progress",
    ]
    for text in texts:
        args += ["--set", text]
    # Resolve exactly as `reedrl train` will from these arguments, so a bad value fails now.
    overrides: dict[str, Any] = {"seed": point["seed"]}
    overrides.update(dict(parse_override(text) for text in texts))
    try:
        config = resolve_config(task, algo=method.algo, profile=spec.profile, overrides=overrides, aux=method.aux)
        _check_components(config, checked)
    except ReedrlError as exc:
        raise ConfigError(f"run {name}: {exc}") from None
    return SweepRun(name=name, directory=directory, method=method.name, config=config, train_args=tuple(args), depends_on=depends_on)


def _check_components(config: RunConfig, checked: set[str]) -> None:
    """Names the components reject (teacher, sampler, device), once per distinct setting."""
    from reedrl.runs.train import check_components

    # reward_from names a run that may not exist yet; train checks it when the run starts.
    config = dataclasses.replace(config, reward_from=None)
    pebble = config.pebble
    key = json.dumps(
        [config.task, config.algo, config.device, config.episode_length, config.env_kwargs, pebble.teacher, pebble.teacher_overrides,
         pebble.sampler, pebble.candidate_multiplier, pebble.segment_length],
        sort_keys=True, default=str,
    )
    if key not in checked:
        check_components(config)
        checked.add(key)


def _set_text(key: str, value: Any) -> str:
    """``key=value`` that ``parse_override`` reads back as ``value`` (quoted when it must be)."""
    text = format_value(value)
    parsed = parse_override(f"{key}={text}")[1]
    if type(parsed) is not type(value) or parsed != value:
        text = json.dumps(value)
    return f"{key}={text}"


# ---------------------------------------------------------------------- run directory state
def run_state(run: SweepRun) -> str:
    """``done`` (summary.json written), ``resumable`` (config.json: ``train --resume``) or ``new``.

    A directory holding a config other than the spec's (``threads`` aside) raises
    :class:`RunDirectoryError` naming the differences, as does one that is not a run directory.
    A folder left empty (or with only the temporary config) by a kill inside ``train``'s
    directory creation counts as new.
    """
    path = run.directory
    if not path.exists():
        return "new"
    if not (path / CONFIG_FILE).is_file():
        if all(p.name == f".{CONFIG_FILE}.tmp" for p in path.iterdir()):
            return "new"
        raise RunDirectoryError(
            f"run {run.name}: {path} exists but is not a reedrl run directory (no {CONFIG_FILE}); "
            "move it away or choose another --out"
        )
    stored = RunDirectory.open(path).config.to_dict()
    expected = run.config.to_dict()
    differences = [
        f"{key}: {_flat(stored).get(key)!r} in the directory, {value!r} in the spec"
        for key, value in _flat(expected).items()
        if key != "threads" and _flat(stored).get(key) != value
    ]
    if differences:
        raise RunDirectoryError(
            f"run {run.name}: {path} holds a different config ({'; '.join(differences[:5])}); "
            "restore the spec, or move the directory away to re-run it"
        )
    return "done" if (path / SUMMARY_FILE).is_file() else "resumable"


@dataclass(frozen=True)
class ComputeEstimate:
    """Run time a sweep's unfinished runs still need, judged from its finished ones."""

    seconds: float
    """Estimated run time (summed over runs, not divided by workers) of the runs in ``estimated``."""
    estimated: tuple[str, ...]
    """Unfinished runs estimated: a finished run of the same kind (all but the seed) exists."""
    unknown: tuple[str, ...]
    """Unfinished runs with no finished run of their kind to go by (not in ``seconds``)."""
    finished: int
    """Finished runs whose recorded wall time the estimate used."""


def run_kind(name: str) -> str:
    """A run's name without its seed: ``walker-walk/pebble-fb50-oracle-s3`` -> ``walker-walk/pebble-fb50-oracle``."""
    return name.rsplit("-s", 1)[0]


def estimate_compute(runs: Iterable[SweepRun], states: Mapping[str, str]) -> ComputeEstimate:
    """What the unfinished ``runs`` still cost: each is the median run time of the finished
    runs of its kind (same task, method, feedback, teacher and extra axes; any seed), times the
    share of its steps not yet checkpointed. A finished run's time is its CPU time per torch
    thread where its summary has one and its thread count is set (capped at its wall time), else
    its wall time: CPU time leaves out the time a run was paused or waited for a core. Either is
    what the run took on its machine, so this is an estimate for the same machine, not a promise."""
    runs = list(runs)
    times: dict[str, list[float]] = {}
    for run in runs:
        if states[run.name] == "done":
            seconds = recorded_run_time(run.directory, run.config.threads)
            if seconds is not None:
                times.setdefault(run_kind(run.name), []).append(seconds)
    seconds, estimated, unknown = 0.0, [], []
    for run in runs:
        if states[run.name] == "done":
            continue
        kind = times.get(run_kind(run.name))
        if not kind:
            unknown.append(run.name)
            continue
        left = 1.0 - min(RunDirectory(run.directory, run.config).latest_checkpoint_step(), run.config.steps) / run.config.steps
        seconds += statistics.median(kind) * left
        estimated.append(run.name)
    return ComputeEstimate(seconds, tuple(estimated), tuple(unknown), sum(len(v) for v in times.values()))


def describe_estimate(estimate: ComputeEstimate, workers: int | None) -> str | None:
    """One line for the dry run and the sweep's banner; None when nothing is left to run."""
    if not estimate.estimated and not estimate.unknown:
        return None
    parts = []
    if estimate.estimated:
        hours = estimate.seconds / 3600
        per_worker = f", about {hours / workers:.1f} h with {workers} workers" if workers and workers > 1 else ""
        parts.append(
            f"about {hours:.1f} h of run time for {_runs(len(estimate.estimated))}{per_worker} (each: the median "
            f"run time of the finished runs of its kind, {estimate.finished} in all, CPU time per thread where recorded, "
            f"less the share its checkpoint holds)"
        )
    if estimate.unknown:
        shown = ", ".join(estimate.unknown[:3]) + (", ..." if len(estimate.unknown) > 3 else "")
        one = len(estimate.unknown) == 1
        parts.append(f"{_runs(len(estimate.unknown))} not estimated (no finished run of {'its' if one else 'their'} kind): {shown}")
    return "compute left: " + "; ".join(parts)


def _runs(count: int) -> str:
    return f"{count} run" if count == 1 else f"{count} runs"


def recorded_run_time(directory: Path, threads: int | None) -> float | None:
    """A finished run's running time from its summary: ``cpu_time_s / threads`` capped at
    ``wall_time_s`` where both are recorded and ``threads`` is known, else ``wall_time_s``;
    None when the summary has neither."""
    try:
        summary = json.loads((directory / SUMMARY_FILE).read_text())
        wall, cpu = summary.get("wall_time_s"), summary.get("cpu_time_s")
    except (OSError, ValueError, AttributeError):
        return None
    if not (isinstance(wall, int | float) and wall > 0):
        return None
    if threads and isinstance(cpu, int | float) and cpu > 0:
        return min(float(wall), cpu / threads)
    return float(wall)


def log_path(root: Path, run: SweepRun) -> Path:
    """Where a run's output goes: ``OUT/.sweep-logs/<task>/<run>.log`` (outside the run directory,
    which ``train`` must create itself)."""
    return root / LOG_DIR / f"{run.name}.log"


def sweep_out(spec: SweepSpec, out: str | Path | None = None) -> Path:
    """OUT, absolute: ``out`` (the CLI's --out), else the spec's ``out``, else ``runs/<name>``."""
    return Path(out if out is not None else spec.out if spec.out is not None else Path("runs") / spec.name).resolve()


def python_command(args: Iterable[str]) -> list[str]:
    """The full command for ``python -m reedrl ARGS`` with this interpreter."""
    return [sys.executable, "-m", "reedrl", *args]


# ---------------------------------------------------------------------- spec validation helpers
def _mapping(value: Any, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{where} must be a mapping, got {type(value).__name__} {value!r}")
    for key in value:
        if not isinstance(key, str):
            raise ConfigError(f"{where}: key {key!r} must be a string")
    return value


def _check_keys(data: Mapping[str, Any], valid: Iterable[str], kind: str) -> None:
    valid = tuple(valid)
    for key in data:
        if key not in valid:
            raise ConfigError(f"unknown {kind} {key!r}; valid keys: {', '.join(valid)}")


def _normalise(value: Any) -> Any:
    """YAML values as ``--set`` reads them: ``"1e-3"`` (a YAML string) is the float 0.001."""
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _overrides(value: Any, where: str) -> dict[str, Any]:
    result = {}
    for key, item in _mapping(value, where).items():
        _check_config_key(key, where)
        result[key] = _normalise(item)
    return result


def _check_config_key(key: str, where: str) -> None:
    """Raise ConfigError unless ``key`` is a dotted RunConfig field, listing the valid ones."""
    node: Any = RunConfig(task="toy/point-reach").to_dict()
    parts = key.split(".")
    for i, part in enumerate(parts):
        if ".".join(parts[:i]) in FREE_MAPPINGS:
            return  # a key of a mapping field (env_kwargs.x): the user's own
        if not isinstance(node, dict) or part not in node:
            if isinstance(node, dict):
                valid = ", ".join(sorted(node))
                prefix = ".".join(parts[:i])
                raise ConfigError(f"{where}: unknown config key {key}; valid keys{' under ' + prefix if prefix else ''}: {valid}")
            raise ConfigError(f"{where}: unknown config key {key} ({'.'.join(parts[:i])} is not a group)")
        node = node[part]
    if isinstance(node, dict) and key not in FREE_MAPPINGS:
        raise ConfigError(f"{where}: {key} is a group; set one of its keys: {', '.join(sorted(node))}")


def _registered_value(method: str, key: str, kind: str, value: Any) -> None:
    """ConfigError naming ``methods.METHOD.KEY`` unless ``value`` is a registered ``kind``."""
    valid = registry.names(kind)
    if value not in valid:
        raise ConfigError(f"methods.{method}.{key}: unknown {registry.KINDS[kind]} {value!r}; valid choices: {', '.join(valid)}")


def _method(name: str, value: Any) -> MethodSpec:
    if not _NAME_PART.match(name) or "=" in name:
        raise ConfigError(f"method name {name!r} must be letters, digits and . _ + - (it is part of run names)")
    data = _mapping(value if value is not None else {}, f"methods.{name}")
    _check_keys(data, METHOD_KEYS, f"key of methods.{name}")
    reward_from = data.get("reward_from")
    if reward_from is not None and not isinstance(reward_from, str):
        raise ConfigError(f"methods.{name}.reward_from must be a method name, got {reward_from!r}")
    if "algo" not in data and reward_from is None:
        raise ConfigError(f"methods.{name} needs algo ({', '.join(registry.names('algo'))})")
    algo = data.get("algo", "sac")
    _registered_value(name, "algo", "algo", algo)
    if reward_from is not None and algo != "sac":
        raise ConfigError(f"methods.{name}: reward_from needs algo sac (SAC trains on the frozen reward), got {algo}")
    aux = data.get("aux", "none")
    _registered_value(name, "aux", "aux", aux)
    reward_net = data.get("reward_net")
    if reward_net is not None:
        _registered_value(name, "reward_net", "reward_network", reward_net)
    overrides = _overrides(data.get("overrides") or {}, f"methods.{name}.overrides")
    return MethodSpec(name=name, algo=algo, aux=aux, reward_net=reward_net, overrides=overrides, reward_from=reward_from)


def _indexed_grid(data: Any, index: int, count: int, methods: Mapping[str, MethodSpec]) -> dict[str, tuple[Any, ...]]:
    if count == 1:
        return _grid(_mapping(data, "grid"), methods)
    try:
        return _grid(_mapping(data, f"grid[{index}]"), methods)
    except ConfigError as exc:
        raise ConfigError(f"grid[{index}]: {exc}") from None


def _grid(data: dict[str, Any], methods: Mapping[str, MethodSpec]) -> dict[str, tuple[Any, ...]]:
    grid: dict[str, tuple[Any, ...]] = {}
    for axis, raw in data.items():
        if axis not in NAMED_AXES:
            if axis in SWEEP_KEYS or axis in AXIS_KEYS.values():
                raise ConfigError(
                    f"grid axis {axis!r} is set by the sweep; use the named axes ({', '.join(NAMED_AXES)}) "
                    "or methods"
                )
            try:
                _check_config_key(axis, "grid")
            except ConfigError as exc:
                raise ConfigError(
                    f"unknown grid axis {axis!r}: valid axes are {', '.join(NAMED_AXES)} or a dotted config key ({exc})"
                ) from None
        values = list(raw) if isinstance(raw, (list, tuple)) else [raw]
        if not values:
            raise ConfigError(f"grid.{axis} is empty; give at least one value")
        values = [v if axis in ("task", "method", "teacher") else _normalise(v) for v in values]
        for v in values:
            if isinstance(v, (dict, list)) and axis in NAMED_AXES:
                raise ConfigError(f"grid.{axis} values must be scalars, got {v!r}")
        if len({json.dumps(v, sort_keys=True, default=str) for v in values}) < len(values):
            raise ConfigError(f"grid.{axis} lists a value twice: {values}")
        grid[axis] = tuple(values)
    for axis in REQUIRED_AXES:
        if axis not in grid:
            raise ConfigError(f"grid needs the axis {axis!r} (required: {', '.join(REQUIRED_AXES)})")
    for method in grid["method"]:
        if method not in methods:
            raise ConfigError(f"grid.method: unknown method {method!r}; valid choices (methods): {', '.join(methods)}")
    for seed in grid["seed"]:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"grid.seed values must be non-negative integers, got {seed!r}")
    for feedback in grid.get("feedback", ()):
        if isinstance(feedback, float) and feedback.is_integer():
            feedback = int(feedback)
        if isinstance(feedback, bool) or not isinstance(feedback, int) or feedback <= 0:
            raise ConfigError(f"grid.feedback values must be positive integers, got {feedback!r}")
    if "feedback" in grid:
        grid["feedback"] = tuple(int(v) for v in grid["feedback"])
    return grid


def _flat(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in data.items():
        if isinstance(value, dict) and f"{prefix}{key}" not in FREE_MAPPINGS:
            flat.update(_flat(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = list(value) if isinstance(value, tuple) else value
    return flat
