"""Sweep specs: expansion, deterministic run names, validation, run-directory states, dry run."""

import copy
import fcntl

import pytest
import yaml

from reedrl.errors import BudgetWarning, ConfigError, RunDirectoryError
from reedrl.interfaces.cli import main
from reedrl.runs.config import parse_override
from reedrl.runs.rundir import RunDirectory
from reedrl.sweeps.spec import (
    SweepSpec,
    describe_estimate,
    estimate_compute,
    expand,
    log_path,
    recorded_run_time,
    run_state,
)

SPEC = {
    "name": "cpu-mini",
    "out": "runs/cpu-mini",
    "base": {"steps": 50000, "sac.hidden_units": 256, "pebble.session_every": 4000},  # cpu-mini's schedule: 10 sessions
    "methods": {
        "sac": {"algo": "sac"},
        "pebble": {"algo": "pebble"},
        "reed-contrastive": {"algo": "pebble", "aux": "reed-contrastive", "overrides": {"reed.epochs": 5}},
    },
    "grid": {
        "task": ["walker-walk"],
        "method": ["sac", "pebble", "reed-contrastive"],
        "feedback": [50, 200],
        "teacher": ["oracle", "mistake"],
        "seed": [0, 1],
    },
}


def spec(**changes):
    data = copy.deepcopy(SPEC)
    for key, value in changes.items():
        if value is None:
            data.pop(key)
        else:
            data[key] = value
    return SweepSpec.from_dict(data)


def grid(**changes):
    g = {**SPEC["grid"], **changes}
    return {k: v for k, v in g.items() if v is not None}


def test_expansion_counts_names_and_sac_ignores_feedback_and_teacher(tmp_path):
    runs = expand(spec(), tmp_path)
    # sac: 2 seeds; each pebble method: 2 feedback x 2 teachers x 2 seeds
    assert len(runs) == 2 + 8 + 8
    names = [r.name for r in runs]
    assert len(set(names)) == len(names)
    assert names[:4] == ["walker-walk/sac-s0", "walker-walk/sac-s1", "walker-walk/pebble-fb50-oracle-s0", "walker-walk/pebble-fb50-oracle-s1"]
    assert "walker-walk/reed-contrastive-fb200-mistake-s1" in names
    by_name = {r.name: r for r in runs}
    sac = by_name["walker-walk/sac-s1"]
    assert sac.directory == tmp_path.resolve() / "walker-walk" / "sac-s1"
    assert sac.config.algo == "sac" and sac.config.seed == 1 and sac.config.label == "sac"
    assert sac.config.steps == 50000 and sac.config.sac.hidden_units == 256 and sac.config.threads == 1
    assert not any("pebble.feedback" in a for a in sac.train_args)
    reed = by_name["walker-walk/reed-contrastive-fb200-mistake-s1"]
    assert reed.config.aux == "reed-contrastive" and reed.config.reward.network == "saf"
    assert reed.config.reed.epochs == 5 and reed.config.label == "reed-contrastive"
    assert reed.config.pebble.feedback == 200 and reed.config.pebble.queries_per_session == 20  # paper T4: 200/20
    assert reed.config.pebble.teacher == "mistake"
    assert reed.train_args[:2] == ("train", "dmc/walker-walk")
    assert ("--out", str(reed.directory.parent)) == reed.train_args[reed.train_args.index("--out"):][:2]
    assert reed.resume_args == ("train", "--resume", str(reed.directory), "--no-progress")


def test_expansion_is_deterministic_and_extra_axes_are_in_the_name(tmp_path):
    data = copy.deepcopy(SPEC)
    data["base"] = {**data["base"], "pebble.feedback": 500, "pebble.queries_per_session": 50}  # 50k MetaWorld steps spend 500
    data["grid"] = {"task": ["button-press"], "method": ["pebble"], "seed": [3], "sac.actor_lr": ["1e-3", 3e-4],
                    "reward.ensemble_size": [3]}
    first = expand(SweepSpec.from_dict(data), tmp_path, threads=2)
    # the same grid, axes in another order: same names (extra axes sorted by key) and configs
    data["grid"] = {"reward.ensemble_size": [3], "sac.actor_lr": ["1e-3", 3e-4], "seed": [3], "method": ["pebble"],
                    "task": ["metaworld/button-press-v3"]}
    second = expand(SweepSpec.from_dict(data), tmp_path, threads=2)
    assert [r.name for r in first] == [
        "button-press-v3/pebble-reward.ensemble_size=3-sac.actor_lr=0.001-s3",
        "button-press-v3/pebble-reward.ensemble_size=3-sac.actor_lr=0.0003-s3",
    ]
    assert sorted(r.name for r in second) == sorted(r.name for r in first)
    assert {r.name: r.config for r in first} == {r.name: r.config for r in second}
    assert first[0].config.sac.actor_lr == 0.001 and first[1].config.sac.actor_lr == 0.0003
    assert first[0].config.threads == 2 and first[0].config.task == "metaworld/button-press-v3"


def test_every_set_argument_reads_back_as_the_expanded_config(tmp_path):
    data = copy.deepcopy(SPEC)
    data["methods"]["pebble"]["overrides"] = {"pebble.teacher_overrides": {"beta": 2.0}, "device": "cpu"}
    data["methods"]["reuse"] = {"reward_from": "pebble"}
    data["grid"] = {"task": ["walker-walk"], "method": ["pebble", "reuse"], "seed": [0], "teacher": ["noisy"]}
    pebble, reuse = expand(SweepSpec.from_dict(data), tmp_path / "out: odd")

    def sets(run):
        args = run.train_args
        return dict(parse_override(args[i + 1]) for i, a in enumerate(args) if a == "--set")

    assert sets(pebble)["pebble.teacher_overrides"] == {"beta": 2.0}
    assert sets(pebble)["label"] == "pebble" and sets(pebble)["pebble.teacher"] == "noisy"
    assert pebble.config.pebble.teacher_overrides == {"beta": 2.0} and pebble.config.device == "cpu"
    # a path YAML would read as a mapping ("out: odd") is quoted
    assert sets(reuse)["reward_from"] == str(pebble.directory) == reuse.config.reward_from


def test_reward_reuse_runs_depend_on_their_source(tmp_path):
    data = copy.deepcopy(SPEC)
    data["methods"]["reuse"] = {"reward_from": "pebble"}
    data["grid"] = grid(method=["reuse", "sac", "pebble"], teacher=None)
    runs = {r.name: r for r in expand(SweepSpec.from_dict(data), tmp_path)}
    assert len(runs) == 2 * 2 + 2 + 2 * 2  # reuse keeps the feedback axis, sac does not
    reuse = runs["walker-walk/reuse-fb200-s1"]
    assert reuse.depends_on == "walker-walk/pebble-fb200-s1"
    assert reuse.config.algo == "sac" and reuse.config.reward_from == str(tmp_path.resolve() / "walker-walk" / "pebble-fb200-s1")
    assert reuse.config.pebble.feedback == 200 and reuse.config.label == "reuse"
    assert runs["walker-walk/sac-s0"].depends_on is None


@pytest.mark.parametrize(
    "change,needles",
    [
        ({"nmae": "x"}, ["'nmae'", "name, out, profile, base, methods, grid"]),
        ({"name": None}, ["'name'"]),
        ({"profile": "fast"}, ["fast", "paper, bpref, demo"]),
        ({"base": {"sac.hidden_unit": 3}}, ["base", "sac.hidden_unit", "hidden_units"]),
        ({"base": {"seed": 3}}, ["seed", "set by the sweep"]),
        ({"base": {"pebble.feedback": 50}}, ["pebble.feedback", "grid axis"]),
        ({"methods": {"pebble": {"algo": "pebble", "auxx": "none"}}}, ["'auxx'", "algo, aux, reward_net, overrides, reward_from"]),
        ({"methods": {"pebble": {"algo": "ddpg"}}}, ["ddpg", "sac, pebble, ppo, prefppo"]),
        ({"methods": {"pebble": {"aux": "none"}}}, ["methods.pebble needs algo"]),
        ({"methods": {"pebble": {"algo": "pebble", "reward_net": "big"}}}, ["big", "base, saf"]),
        ({"methods": {"pebble": {"algo": "pebble", "overrides": {"reed.epoch": 5}}}}, ["methods.pebble.overrides", "reed.epoch", "epochs"]),
        ({"methods": {**SPEC["methods"], "reuse": {"reward_from": "pebbel"}}}, ["pebbel", "valid choices: sac, pebble, reed-contrastive, reuse"]),
        ({"methods": {**SPEC["methods"], "reuse": {"reward_from": "sac"}}}, ["algo pebble"]),
        ({"methods": {**SPEC["methods"], "reuse": {"reward_from": "pebble"}}, "grid": grid(method=["reuse"])}, ["pebble is not in grid.method"]),
        ({"methods": {"a/b": {"algo": "sac"}}}, ["a/b"]),
        ({"grid": grid(sede=[0], seed=None)}, ["'sede'", "task, method, feedback, teacher, seed", "valid keys"]),
        ({"grid": grid(seed=None)}, ["'seed'", "task, method, seed"]),
        ({"grid": grid(method=["sac", "pebbel"])}, ["pebbel", "sac, pebble, reed-contrastive"]),
        ({"grid": grid(seed=[0, 0])}, ["grid.seed", "twice"]),
        ({"grid": grid(seed=[-1])}, ["grid.seed"]),
        ({"grid": grid(feedback=[0])}, ["grid.feedback"]),
        ({"grid": grid(**{"pebble.feedback": [50]})}, ["pebble.feedback", "named axes"]),
        ({"grid": grid(**{"sac": [1]})}, ["'sac'", "is a group"]),
    ],
)
def test_bad_specs_name_the_key_and_the_valid_ones(change, needles):
    with pytest.raises(ConfigError) as info:
        spec(**change)
    for needle in needles:
        assert needle in str(info.value), str(info.value)


@pytest.mark.parametrize(
    "grid_change,needles",
    [
        ({"task": ["walker-wlak"]}, ["grid.task", "walker-wlak", "dmc/walker-walk"]),
        ({"feedback": [50, 77]}, ["run walker-walk/pebble-fb77-oracle-s0", "pebble.feedback=77"]),
        ({"teacher": ["wizard"]}, ["run walker-walk/pebble-fb50-wizard-s0", "oracle"]),
        ({"sac.critic_lr": [-1]}, ["critic_lr"]),
        ({"sac.batch_size": ["wide"]}, ["sac.batch_size", "integer"]),
        ({"pebble.sampler": ["a b"]}, ["'pebble.sampler=a b'", "run directory name"]),
    ],
)
def test_bad_values_fail_at_expansion_naming_the_run(tmp_path, grid_change, needles):
    with pytest.raises(ConfigError) as info:
        expand(spec(grid=grid(**grid_change)), tmp_path)
    for needle in needles:
        assert needle in str(info.value), str(info.value)
    assert not any(tmp_path.iterdir())


def test_run_states_from_the_run_directory(tmp_path):
    sac0, sac1, *rest = expand(spec(), tmp_path)
    assert run_state(sac0) == "new"
    RunDirectory.create(sac0.directory, sac0.config)
    assert run_state(sac0) == "resumable"  # config.json, no summary: train --resume
    (sac0.directory / "summary.json").write_text("{}")
    assert run_state(sac0) == "done"
    # the temporary file of a creation killed half-way: nothing trained, start anew
    sac1.directory.mkdir(parents=True)
    (sac1.directory / ".config.json.tmp").write_text("{")
    assert run_state(sac1) == "new"
    (sac1.directory / "notes.txt").write_text("mine")
    with pytest.raises(RunDirectoryError, match="not a reedrl run directory"):
        run_state(sac1)


def test_a_directory_with_another_config_is_refused_naming_the_difference(tmp_path):
    (run,) = [r for r in expand(spec(), tmp_path) if r.name == "walker-walk/sac-s0"]
    RunDirectory.create(run.directory, run.config)
    changed = expand(spec(base={"steps": 48000, "sac.hidden_units": 256, "pebble.session_every": 4000}), tmp_path)[0]
    with pytest.raises(RunDirectoryError, match="steps: 50000 in the directory, 48000 in the spec"):
        run_state(changed)
    # a different thread count is not a different run
    assert run_state(expand(spec(), tmp_path, threads=3)[0]) == "resumable"


def write_spec(tmp_path, data):
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_dry_run_lists_states_and_commands_and_runs_nothing(tmp_path, capsys):
    data = copy.deepcopy(SPEC)
    data["grid"] = grid(method=["sac", "pebble"], feedback=[50], teacher=None)
    path = write_spec(tmp_path, data)
    out = tmp_path / "sweep-out"
    runs = expand(SweepSpec.from_dict(data), out)
    assert [r.name for r in runs] == ["walker-walk/sac-s0", "walker-walk/sac-s1", "walker-walk/pebble-fb50-s0", "walker-walk/pebble-fb50-s1"]
    done, resumable, _, busy = runs
    RunDirectory.create(done.directory, done.config).write_summary({"steps": 1})
    RunDirectory.create(resumable.directory, resumable.config)
    lock = log_path(out, busy)
    lock.parent.mkdir(parents=True)
    with open(lock, "a") as held:  # another sweep is running this run now
        fcntl.flock(held.fileno(), fcntl.LOCK_EX)
        assert main(["sweep", str(path), "--out", str(out), "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == f"sweep cpu-mini: 4 runs in {out} (1 done, 1 resumable, 2 new)"
    assert lines.pop().startswith("compute left: ")  # the estimate's own test is below
    listed = [(line.split()[0], line.split()[1]) for line in lines[1::2]]
    assert listed == [("done", done.name), ("resumable", resumable.name), ("new", "walker-walk/pebble-fb50-s0"), ("running", busy.name)]
    commands = [line.split() for line in lines[2::2]]
    assert commands[1][-4:] == ["train", "--resume", str(resumable.directory), "--no-progress"]
    assert commands[2][1:4] == ["-m", "reedrl", "train"] and "pebble.feedback=50" in commands[2]
    assert sorted(p.name for p in (out / "walker-walk").iterdir()) == ["sac-s0", "sac-s1"]  # nothing new written


def test_cli_bad_spec_is_one_line_exit_2(tmp_path, capsys):
    data = copy.deepcopy(SPEC)
    data["grid"]["sede"] = [1]
    assert main(["sweep", str(write_spec(tmp_path, data)), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("reedrl: error: unknown grid axis 'sede'")
    assert main(["sweep", str(tmp_path / "missing.yaml")]) == 2
    assert "cannot read sweep spec" in capsys.readouterr().err
    assert main(["sweep", str(write_spec(tmp_path, SPEC)), "--backend", "slurm", "--dry-run"]) == 2
    assert "valid choices: local, ray" in capsys.readouterr().err
    assert main(["sweep", str(write_spec(tmp_path, SPEC)), "--only", "quadruped", "--dry-run"]) == 2
    assert "matches none of the 18 runs" in capsys.readouterr().err


def test_only_selects_runs_by_substring(tmp_path, capsys):
    path = write_spec(tmp_path, SPEC)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o"), "--only", "fb200-mistake", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("sweep cpu-mini: 4 runs")
    assert all("fb200-mistake" in line for line in lines[1::2])


def test_a_list_of_grids_is_their_union_with_shared_runs_kept_once(tmp_path):
    dmc = {"task": ["walker-walk"], "method": ["sac", "pebble"], "feedback": [50], "teacher": ["oracle"], "seed": [0]}
    labellers = {**dmc, "teacher": ["oracle", "mistake"]}
    metaworld = {"task": ["button-press"], "method": ["pebble"], "feedback": [2500], "teacher": ["oracle"], "seed": [0]}
    # the presets' schedules (MetaWorld: 2,500 queries resolve to the 1,176 its 500k steps can spend)
    with pytest.warns(BudgetWarning, match="pebble.feedback=1176"):
        runs = expand(spec(grid=[dmc, labellers, metaworld], base={"sac.hidden_units": 256}), tmp_path)
    assert [r.name for r in runs] == [
        "walker-walk/sac-s0",
        "walker-walk/pebble-fb50-oracle-s0",
        "walker-walk/pebble-fb50-mistake-s0",  # the labeller grid's oracle run and SAC are already listed
        "button-press-v3/pebble-fb2500-oracle-s0",
    ]
    assert runs[-1].config.pebble.feedback_requested == 2500 and runs[-1].config.pebble.queries_per_session == 12
    with pytest.raises(ConfigError, match=r"grid\[1\]"):
        spec(grid=[dmc, {**dmc, "colour": ["red"]}])
    with pytest.raises(ConfigError, match="empty list"):
        spec(grid=[])


def test_an_out_folder_that_cannot_be_created_is_one_line_exit_2(tmp_path, capsys):
    data = copy.deepcopy(SPEC)
    data["grid"] = grid(method=["sac"], feedback=None, teacher=None)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    out = blocker / "sweep-out"
    assert main(["sweep", str(write_spec(tmp_path, data)), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"reedrl: error: --out {out}: cannot create the sweep folder"), err
    assert blocker.read_text() == "not a folder"


def test_the_dry_run_estimates_the_compute_left_from_the_finished_runs_of_each_kind(tmp_path, capsys):
    data = copy.deepcopy(SPEC)
    data["grid"] = grid(method=["sac", "pebble", "reed-contrastive"], feedback=[50], teacher=None, seed=[0, 1, 2])
    path = write_spec(tmp_path, data)
    out = tmp_path / "sweep-out"
    runs = {r.name: r for r in expand(SweepSpec.from_dict(data), out)}

    def finish(name: str, wall: float | None) -> None:
        run = runs[f"walker-walk/{name}"]
        RunDirectory.create(run.directory, run.config).write_summary({"steps": 50000, **({"wall_time_s": wall} if wall else {})})

    finish("sac-s0", 600.0)
    finish("pebble-fb50-s0", 3000.0)
    finish("pebble-fb50-s1", 5000.0)  # median of 3000 and 5000: 4000 s per PEBBLE run
    finish("reed-contrastive-fb50-s0", None)  # an old summary without a wall time: not counted
    half = runs["walker-walk/pebble-fb50-s2"]
    RunDirectory.create(half.directory, half.config)
    (half.directory / "checkpoints").mkdir()
    (half.directory / "checkpoints" / "LATEST").write_text("ckpt-000025000")  # half its 50k steps done
    states = {name: run_state(run) for name, run in runs.items()}
    estimate = estimate_compute(runs.values(), states)
    # sac s1, s2 at 600 s each, PEBBLE s2 at half of 4000 s; the REED runs have nothing to go by
    assert estimate.seconds == pytest.approx(2 * 600 + 2000)
    assert estimate.estimated == ("walker-walk/sac-s1", "walker-walk/sac-s2", "walker-walk/pebble-fb50-s2")
    assert estimate.unknown == ("walker-walk/reed-contrastive-fb50-s1", "walker-walk/reed-contrastive-fb50-s2")
    assert estimate.finished == 3
    assert main(["sweep", str(path), "--out", str(out), "--dry-run", "--workers", "2"]) == 0
    line = capsys.readouterr().out.splitlines()[-1]
    assert line.startswith("compute left: about 0.9 h of run time for 3 runs, about 0.4 h with 2 workers"), line
    assert "2 runs not estimated (no finished run of their kind): walker-walk/reed-contrastive-fb50-s1, " in line
    for name in ("reed-contrastive-fb50-s1", "reed-contrastive-fb50-s2"):
        finish(name, 100.0)
    finish("sac-s1", 1.0)
    finish("sac-s2", 1.0)
    RunDirectory.open(half.directory).write_summary({"steps": 50000, "wall_time_s": 1.0})
    states = {name: run_state(run) for name, run in runs.items()}
    assert describe_estimate(estimate_compute(runs.values(), states), 2) is None  # nothing left


def test_the_estimate_counts_cpu_time_per_thread_so_a_paused_run_does_not_inflate_it(tmp_path):
    data = copy.deepcopy(SPEC)
    data["grid"] = grid(method=["sac"], feedback=None, teacher=None, seed=[0, 1, 2, 3])
    runs = {r.name: r for r in expand(SweepSpec.from_dict(data), tmp_path / "out", threads=2)}

    def finish(seed: int, **times: float) -> None:
        run = runs[f"walker-walk/sac-s{seed}"]
        RunDirectory.create(run.directory, run.config).write_summary({"steps": 50000, **times})

    finish(0, wall_time_s=3000.0, cpu_time_s=1200.0)  # paused for half its wall time: 600 s per thread
    finish(1, wall_time_s=500.0, cpu_time_s=1400.0)  # more CPU per thread than wall: the wall time counts
    finish(2, wall_time_s=800.0)  # no CPU time recorded (resumed from an older checkpoint)
    states = {name: run_state(run) for name, run in runs.items()}
    estimate = estimate_compute(runs.values(), states)
    assert estimate.estimated == ("walker-walk/sac-s3",)
    assert estimate.seconds == pytest.approx(600.0)  # the median of 600, 500 and 800
    assert recorded_run_time(runs["walker-walk/sac-s0"].directory, None) == 3000.0  # thread count unknown
