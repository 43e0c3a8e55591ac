"""``reedrl report`` on synthetic run directories whose numbers are known by construction."""

import csv
import json
import math

import numpy as np
import pytest

from reedrl.errors import ReportError, RunDirectoryError, UnknownNameError
from reedrl.experiments.presets import resolve_config
from reedrl.experiments.report import (
    build_report,
    discover_runs,
    format_feedback,
    method_name,
    probe_variance,
)
from reedrl.experiments.report_render import to_latex, to_markdown, write_report
from tests.conftest import run_cli

STEPS = [10_000, 20_000, 30_000]
WALKER_SAC = [[100.0, 200.0, 400.0], [300.0, 200.0, 400.0]]  # two seeds
WALKER_REF = np.mean(WALKER_SAC, axis=0)  # [200, 200, 400]
PROBE = [[0.0, 1.0], [2.0, 1.0], [4.0, 1.0]]  # per-transition variances 8/3 and 0 -> 4/3


def write_run(root, name, config, returns, steps=STEPS, finished=True, probe=None, source=None, success=None):
    """A run directory as RunDirectory and the training loop write it."""
    path = root / name
    path.mkdir(parents=True)
    meta = {"reedrl_run": "0.1.0", "git_commit": "0123456789abcdef", "config": config.to_dict()}
    (path / "config.json").write_text(json.dumps(meta))
    success = [math.nan] * len(steps) if success is None else success
    with open(path / "eval.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["step", "episode", "eval_return", "eval_return_std", "success_rate", "feedback_used",
                         "feedback_labelled", "reward_accuracy", "wall_time"])
        for i, (step, value) in enumerate(zip(steps, returns, strict=True)):
            writer.writerow([step, i, value, 0.0, success[i], 0, 0, math.nan, 1.0])
    if finished:
        (path / "summary.json").write_text(json.dumps({"task": config.task, "seed": config.seed, "wall_time_s": 360.0, "device": "cpu"}))
    if probe is not None:
        with open(path / "reward_probe.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["step", "session"] + [f"r{i:04d}" for i in range(len(probe[0]))])
            for i, row in enumerate(probe):
                writer.writerow([STEPS[0] + i, i, *row])
    if source is not None:
        (path / "reward_source.json").write_text(json.dumps(source))
    return path


def pebble(task="walker-walk", seed=0, feedback=500, teacher="oracle", aux="none", **overrides):
    return resolve_config(task, algo="pebble", aux=aux,
                          overrides={"seed": seed, "pebble.feedback": feedback, "pebble.teacher": teacher, **overrides})


def sac(task="walker-walk", seed=0, **overrides):
    return resolve_config(task, algo="sac", overrides={"seed": seed, **overrides})


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    for seed, returns in enumerate(WALKER_SAC):
        write_run(root, f"sweep/walker-sac-s{seed}", sac(seed=seed), returns)
    # PEBBLE, oracle, 500: seeds at exactly 0.5 and 0.7 of the reference -> 0.60 (0.14)
    for seed, ratio in enumerate([0.5, 0.7]):
        write_run(root, f"sweep/walker-pebble-s{seed}", pebble(seed=seed), ratio * WALKER_REF, probe=np.array(PROBE) * (seed + 1))
    # REED contrastive, oracle, 500: 0.9 both seeds, one with an extra eval step the reference lacks
    write_run(root, "sweep/walker-reed-s0", pebble(seed=0, aux="reed-contrastive"), 0.9 * WALKER_REF)
    write_run(root, "sweep/walker-reed-s1", pebble(seed=1, aux="reed-contrastive"),
              [*(0.9 * WALKER_REF), 5.0], steps=[*STEPS, 40_000])
    # feedback 50: PEBBLE at exactly half; REED at a quarter (PEBBLE is best there)
    write_run(root, "sweep/walker-pebble-f50-s0", pebble(seed=0, feedback=50), 0.5 * WALKER_REF)
    write_run(root, "sweep/walker-reed-f50-s0", pebble(seed=0, feedback=50, aux="reed-contrastive"), 0.25 * WALKER_REF)
    # the mistake teacher (per-teacher table only)
    write_run(root, "teachers/walker-pebble-mistake-s0", pebble(seed=0, teacher="mistake"), 0.3 * WALKER_REF)
    write_run(root, "teachers/walker-reed-mistake-s0", pebble(seed=0, teacher="mistake", aux="reed-contrastive"), 0.4 * WALKER_REF)
    # a labelled method, an unfinished run and a duplicate copy of a seed
    write_run(root, "labelled/walker-custom-s0", pebble(seed=0, label="My method"), 0.2 * WALKER_REF)
    write_run(root, "sweep/walker-pebble-s2", pebble(seed=2), 0.1 * WALKER_REF, finished=False)
    write_run(root, "zz-copy/walker-pebble-s0", pebble(seed=0), 0.0 * WALKER_REF)
    # reward reuse of the PEBBLE oracle-500 reward: 0.8 of the reference
    source = {"reedrl_run": "0.1.0", "config": pebble(seed=0).to_dict()}
    write_run(root, "reuse/walker-reuse-s0", sac(seed=0, reward_from=str(root / "sweep/walker-pebble-s0")), 0.8 * WALKER_REF, source=source)
    # MetaWorld button press without any SAC reference
    write_run(root, "mw/button-pebble-s0", pebble("button-press", feedback=10_000), [10.0, 20.0, 30.0], success=[0.0, 0.5, 1.0])
    # not runs: a foreign config.json and an empty folder
    (root / "other").mkdir()
    (root / "other" / "config.json").write_text(json.dumps({"lr": 1}))
    (root / "empty").mkdir()
    return root


@pytest.fixture(scope="module")
def report(runs_dir):
    return build_report(runs_dir)


def test_cells_are_mean_and_sd_over_seeds_of_the_normalised_return(report):
    table = report.main
    assert table.fixed == {"teacher": "oracle"}
    assert table.rows[:2] == [("dmc/walker-walk", 500), ("dmc/walker-walk", 50)]
    assert table.columns == ["PEBBLE", "REED (contrastive)", "My method"]
    cell = table.cell(("dmc/walker-walk", 500), "PEBBLE")
    assert cell.values == pytest.approx((0.5, 0.7)) and cell.n == 2
    assert cell.mean == pytest.approx(0.6) and cell.sd == pytest.approx(np.std([0.5, 0.7], ddof=1))
    assert table.text(("dmc/walker-walk", 500), "PEBBLE") == "0.60 (0.14)"
    # the extra step at 40k (not in the reference) is ignored, not compared against nothing
    assert table.text(("dmc/walker-walk", 500), "REED (contrastive)") == "0.90 (0.00)"
    assert table.text(("dmc/walker-walk", 50), "PEBBLE") == "0.50 (-)"  # one seed: no s.d.
    assert table.text(("dmc/walker-walk", 50), "My method") == "-"
    assert table.text(("dmc/walker-walk", 500), "My method") == "0.20 (-)"


def test_best_of_each_row_is_bold_in_markdown_and_latex(report):
    table = report.main
    assert table.bold >= {(("dmc/walker-walk", 500), "REED (contrastive)"), (("dmc/walker-walk", 50), "PEBBLE")}
    assert (("dmc/walker-walk", 500), "PEBBLE") not in table.bold
    markdown = to_markdown(table)
    assert "**0.90 (0.00)**" in markdown and "**0.50 (-)**" in markdown and "**0.60 (0.14)**" not in markdown
    assert "| dmc/walker-walk | 500 | 0.60 (0.14) | **0.90 (0.00)** | 0.20 (-) |" in markdown
    latex = to_latex(table)
    assert r"\textbf{0.90 (0.00)}" in latex and r"\textbf{0.60 (0.14)}" not in latex
    assert r"\toprule" in latex and r"\bottomrule" in latex


def test_mean_row_covers_methods_present_in_every_row(report):
    table = report.main
    mean_row = ("Mean", None)
    # walker 500/50 and button press (n/a: no reference) -> no method has a value in every row
    assert ("metaworld/button-press-v3", 10_000) in table.rows
    assert mean_row not in table.rows


def test_missing_reference_is_named_and_strict_makes_it_an_error(runs_dir, report, tmp_path):
    note = "no ground-truth SAC runs for task metaworld/button-press-v3: normalised returns for metaworld/button-press-v3 cannot be computed"
    assert report.missing_references == ["metaworld/button-press-v3"]
    assert note in report.notes
    assert report.main.text(("metaworld/button-press-v3", 10_000), "PEBBLE") == "n/a"
    with pytest.raises(ReportError, match="metaworld/button-press-v3"):
        build_report(runs_dir, strict=True)
    write_report(report, tmp_path, figures=False)
    assert note in (tmp_path / "normalized_returns.md").read_text()
    assert note in (tmp_path / "report.md").read_text()


def test_reference_is_found_by_config_and_mean_curve_is_over_seeds(runs_dir, tmp_path):
    for seed, returns in enumerate(WALKER_SAC):
        write_run(tmp_path, f"gt-{seed}", sac(seed=seed, label="Ground truth"), returns)
    write_run(tmp_path, "pebble", pebble(), 0.5 * WALKER_REF)
    report = build_report(tmp_path, strict=True)
    assert report.references["dmc/walker-walk"].mean.tolist() == WALKER_REF.tolist()
    assert report.main.columns == ["PEBBLE"]  # the labelled SAC is the reference, not a method
    assert report.main.text(("dmc/walker-walk", 500), "PEBBLE") == "0.50 (-)"


def test_skipped_runs_are_listed_with_the_reason(runs_dir, report):
    skipped = " ".join(n for n in report.notes if n.startswith("skipped"))
    assert "unfinished" in skipped and "sweep/walker-pebble-s2" in skipped
    assert "zz-copy/walker-pebble-s0" in skipped and "same method, condition and seed" in skipped
    names = {r.name for r in report.runs}
    assert "other" not in names and "sweep/walker-pebble-s2" not in names
    runs, _ = discover_runs(runs_dir, include_unfinished=True)
    assert "sweep/walker-pebble-s2" in {r.name for r in runs}


def test_per_teacher_table_rows_and_columns(report):
    table = report.by_teacher
    assert table is not None and table.columns == ["oracle", "mistake", "Mean"]
    assert table.rows[:2] == [("dmc/walker-walk", 500, "PEBBLE"), ("dmc/walker-walk", 500, "REED (contrastive)")]
    assert table.text(("dmc/walker-walk", 500, "PEBBLE"), "mistake") == "0.30 (-)"
    assert table.text(("dmc/walker-walk", 500, "REED (contrastive)"), "mistake") == "0.40 (-)"
    assert table.text(("dmc/walker-walk", 500, "PEBBLE"), "Mean") == "0.45"  # (0.60 + 0.30) / 2
    assert table.text(("dmc/walker-walk", 500, "REED (contrastive)"), "Mean") == "0.65"
    assert table.text(("dmc/walker-walk", 50, "PEBBLE"), "Mean") == "-"  # no mistake run at 50
    assert ((("dmc/walker-walk", 500, "REED (contrastive)"), "mistake")) in table.bold
    assert ((("dmc/walker-walk", 500, "PEBBLE"), "mistake")) not in table.bold


def test_main_table_teacher_can_be_chosen(runs_dir):
    report = build_report(runs_dir, teacher="mistake")
    assert report.main.rows[0] == ("dmc/walker-walk", 500)
    assert report.main.text(("dmc/walker-walk", 500), "PEBBLE") == "0.30 (-)"
    with pytest.raises(UnknownNameError, match="mistake, oracle"):
        build_report(runs_dir, teacher="wizard")


def test_stability_is_the_mean_over_probe_transitions_of_the_variance_across_updates(report):
    assert probe_variance(np.array(PROBE)) == pytest.approx((8 / 3 + 0) / 2)
    table = report.stability
    cell = table.cell(("dmc/walker-walk", 500, "oracle"), "PEBBLE")
    # seed 1's probe is twice seed 0's, so its variance is four times as large
    assert cell.values == pytest.approx((4 / 3, 16 / 3))
    assert cell.mean == pytest.approx(10 / 3) and cell.n == 2
    assert table.bold == set()  # one method per row: nothing to compare
    assert any("without reward_probe.csv" in n and "sweep/walker-reed-s0" in n for n in report.notes)


def test_reuse_compares_the_joint_and_reused_policies(report):
    run = next(r for r in report.runs if r.kind == "reuse")
    assert (run.method, run.source_method, run.feedback, run.teacher) == ("SAC (reused PEBBLE)", "PEBBLE", 500, "oracle")
    table = report.reuse
    row = ("dmc/walker-walk", 500, "oracle", "PEBBLE")
    assert table.rows == [row]
    assert table.text(row, "Joint") == "0.60 (0.14)" and table.text(row, "Reused") == "0.80 (-)"
    assert (row, "Reused") in table.bold
    assert "SAC (reused PEBBLE)" not in report.main.columns
    lines = dict(report.reuse_curves()[("dmc/walker-walk", 500, "oracle")])
    assert list(lines) == ["SAC", "PEBBLE (joint)", "SAC (reused PEBBLE)"]


def test_learning_curves_have_the_reference_in_every_panel_and_success_for_metaworld(report):
    panels = report.learning_curves()
    assert list(panels) == [("dmc/walker-walk", 500), ("dmc/walker-walk", 50), ("metaworld/button-press-v3", 10_000)]
    for key in [("dmc/walker-walk", 500), ("dmc/walker-walk", 50)]:
        assert panels[key][0][0] == "SAC"
    pebble_500 = dict(panels[("dmc/walker-walk", 500)])["PEBBLE"]
    assert pebble_500.mean == pytest.approx(0.6 * WALKER_REF) and pebble_500.n == 2
    reed_500 = dict(panels[("dmc/walker-walk", 500)])["REED (contrastive)"]
    assert reed_500.steps.tolist() == STEPS  # only the steps both seeds have
    button = dict(panels[("metaworld/button-press-v3", 10_000)])["PEBBLE"]
    assert button.mean.tolist() == [0.0, 0.5, 1.0]


def test_write_report_creates_every_file(report, tmp_path):
    written = write_report(report, tmp_path)
    expected = [
        "normalized_returns.md", "normalized_returns.csv", "normalized_returns.tex", "teachers.md", "teachers.csv",
        "teachers.tex", "learning_curves.png", "learning_curves.pdf", "stability.png", "stability.pdf",
        "stability.csv", "reuse.png", "reuse.pdf", "report.md",
    ]
    for name in expected:
        assert (tmp_path / name).stat().st_size > 0, name
        assert tmp_path / name in written
    assert (tmp_path / "learning_curves.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "learning_curves.pdf").read_bytes()[:4] == b"%PDF"
    with open(tmp_path / "normalized_returns.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    pebble_500 = next(r for r in rows if r["feedback"] == "500" and r["method"] == "PEBBLE")
    assert (pebble_500["task"], pebble_500["teacher"], pebble_500["n"], pebble_500["bold"]) == ("dmc/walker-walk", "oracle", "2", "0")
    assert float(pebble_500["mean"]) == pytest.approx(0.6) and float(pebble_500["sd"]) == pytest.approx(0.1414213562)
    text = (tmp_path / "report.md").read_text()
    assert "![Learning curves](learning_curves.png)" in text and "## Notes" in text
    assert "dmc/walker-walk: 2 seed(s), 3 evaluation steps" in text
    finished = sum(run.finished for run in report.runs)
    assert f"- reedrl commits: `0123456789ab` ({len(report.runs)} runs)" in text
    assert f"- run time: {finished * 0.1:.2f} h summed over {finished} finished runs (median 6.0 min" in text


def test_a_run_without_common_eval_steps_is_noted_or_an_error(tmp_path):
    write_run(tmp_path, "sac", sac(), [1.0, 2.0, 3.0])
    write_run(tmp_path, "pebble", pebble(), [1.0, 2.0], steps=[5, 15])
    report = build_report(tmp_path)
    assert any("pebble: no evaluation step in common" in n for n in report.notes)
    assert report.main.text(("dmc/walker-walk", 500), "PEBBLE") == "n/a"
    with pytest.raises(ReportError, match="no evaluation step in common"):
        build_report(tmp_path, strict=True)


def test_a_directory_without_runs_says_so(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(RunDirectoryError, match="no reedrl runs under"):
        build_report(tmp_path)
    with pytest.raises(RunDirectoryError, match="no such directory"):
        build_report(tmp_path / "missing")


def test_method_names_are_derived_from_the_config():
    assert method_name(sac().to_dict()) == "SAC"
    assert method_name(pebble().to_dict()) == "PEBBLE"
    assert method_name(pebble(**{"reward.network": "saf"}).to_dict()) == "PEBBLE+SAF"
    assert method_name(pebble(aux="reed-distillation").to_dict()) == "REED (distillation)"
    pixels = pebble(aux="reed-contrastive").to_dict()
    pixels["reward"]["obs"] = "pixels"  # a field another branch adds: read from the raw dict
    assert method_name(pixels) == "REED (contrastive) [pixels]"
    assert method_name({**pebble().to_dict(), "aux": "image-aug-contrastive"}) == "Image aug. (contrastive)"
    reuse = sac(reward_from="runs/x").to_dict()
    assert method_name(reuse, pebble(aux="reed-contrastive").to_dict()) == "SAC (reused REED (contrastive))"
    assert method_name(pebble(label="Mine").to_dict()) == "Mine"
    assert method_name(pebble(bonus="rune").to_dict()) == "PEBBLE+RUNE"
    assert method_name(pebble(aux="reed-contrastive", bonus="rune").to_dict()) == "REED (contrastive)+RUNE"
    assert [format_feedback(n) for n in (50, 500, 2500, 10_000)] == ["50", "500", "2.5k", "10k"]


def test_cli_report(runs_dir, tmp_path):
    out = tmp_path / "out"
    result = run_cli("report", str(runs_dir), "--out", str(out), timeout=120)
    assert result.returncode == 0, result.stderr
    assert (out / "report.md").is_file() and (out / "learning_curves.pdf").stat().st_size > 0
    assert "metaworld/button-press-v3" in result.stdout
    result = run_cli("report", str(runs_dir), "--strict", "--out", str(out), timeout=120)
    assert result.returncode == 2 and "reedrl: error: no ground-truth SAC runs for task metaworld/button-press-v3" in result.stderr
    (tmp_path / "empty").mkdir()
    result = run_cli("report", str(tmp_path / "empty"), timeout=120)
    assert result.returncode == 2 and "no reedrl runs under" in result.stderr


def test_seeds_with_different_configs_are_noted_and_the_default_teacher_is_the_most_common(tmp_path):
    write_run(tmp_path, "sac-0", sac(seed=0), [1.0, 2.0, 3.0])
    write_run(tmp_path, "sac-1", sac(seed=1, steps=1000), [1.0, 2.0, 3.0])
    write_run(tmp_path, "noisy-0", pebble(seed=0, teacher="noisy"), [1.0, 2.0, 3.0])
    write_run(tmp_path, "noisy-1", pebble(seed=1, teacher="noisy"), [1.0, 2.0, 3.0])
    write_run(tmp_path, "skip-0", pebble(seed=0, teacher="skip"), [1.0, 2.0, 3.0])
    report = build_report(tmp_path)
    assert report.teacher == "noisy"
    assert report.main.text(("dmc/walker-walk", 500), "PEBBLE") == "1.00 (0.00)"
    assert any(n.startswith("SAC on dmc/walker-walk: its seeds' configs differ in steps") for n in report.notes)
    assert not any("PEBBLE on" in n for n in report.notes)  # same config but the seed


def test_fields_an_older_reedrl_did_not_write_are_noted_apart(tmp_path):
    write_run(tmp_path, "sac-0", sac(seed=0), [1.0, 2.0, 3.0])
    old = write_run(tmp_path, "pebble-0", pebble(seed=0), [1.0, 2.0, 3.0])
    write_run(tmp_path, "pebble-1", pebble(seed=1), [1.0, 2.0, 3.0])
    write_run(tmp_path, "pebble-2", pebble(seed=2, **{"reward.lr": 1e-3}), [1.0, 2.0, 3.0])
    meta = json.loads((old / "config.json").read_text())
    del meta["config"]["pixels"], meta["config"]["reward"]["obs"]  # as written before image observations
    (old / "config.json").write_text(json.dumps(meta))
    notes = [n for n in build_report(tmp_path).notes if n.startswith("PEBBLE on")]
    assert len(notes) == 2, notes
    assert notes[0].endswith("its seeds' configs differ in reward.lr (averaged together anyway)")
    assert "absent from the configs of 1 seed(s)" in notes[1] and notes[1].endswith("pixels.shadows, pixels.size, reward.obs")


def test_a_zero_reference_step_is_named(tmp_path):
    write_run(tmp_path, "sac", sac(), [0.0, 2.0, 3.0])
    write_run(tmp_path, "pebble", pebble(), [1.0, 2.0, 3.0])
    report = build_report(tmp_path)
    assert any("pebble:" in n and "steps [10000]" in n for n in report.notes)
    assert report.main.text(("dmc/walker-walk", 500), "PEBBLE") == "n/a"


def test_final_returns_table_has_sac_in_every_row_of_its_task(report):
    table = report.final
    assert ("dmc/walker-walk", 500) in table.rows and ("dmc/walker-walk", 50) in table.rows
    assert table.columns[0] == "SAC"
    sac_final = float(np.mean([r[-1] for r in WALKER_SAC]))
    for feedback in (50, 500):
        assert table.cell(("dmc/walker-walk", feedback), "SAC").mean == pytest.approx(sac_final)
    pebble_500 = table.cell(("dmc/walker-walk", 500), "PEBBLE")
    assert pebble_500.n == 2 and pebble_500.mean == pytest.approx(0.6 * WALKER_REF[-1])
    assert (("dmc/walker-walk", 500), "SAC") in table.bold  # the reference beats every learned reward here
    assert table.cell(("dmc/walker-walk", 500), "SAC (reused PEBBLE)") is None  # reuse runs have their own table


def test_from_step_leaves_early_evaluations_out_of_the_normalised_return(runs_dir):
    # PEBBLE oracle-500 seeds are 0.5 and 0.7 of the reference at every step: unchanged; the
    # REED seed with an extra step (40k) the reference lacks is unaffected too.
    late = build_report(runs_dir, from_step=STEPS[-1])
    cell = late.main.cell(("dmc/walker-walk", 500), "PEBBLE")
    assert cell.mean == pytest.approx(0.6) and cell.n == 2
    assert f"over the evaluation steps from {STEPS[-1]}" in late.main.caption
    assert "over the evaluation steps from" not in build_report(runs_dir).main.caption
    # after the last shared step nothing is left: the runs are named, not silently scored
    none_left = build_report(runs_dir, from_step=STEPS[-1] + 1)
    assert not none_left.main.cell(("dmc/walker-walk", 500), "PEBBLE").available
    assert any("walker-pebble-s0" in note and "no evaluation step in common" in note for note in none_left.notes)


def test_from_step_drops_the_early_points_that_dominate_short_runs(tmp_path):
    write_run(tmp_path, "sac-s0", sac(seed=0), [10.0, 100.0, 100.0])
    write_run(tmp_path, "pebble-s0", pebble(seed=0), [60.0, 50.0, 50.0])
    every_step = build_report(tmp_path).main.cell(("dmc/walker-walk", 500), "PEBBLE")
    late = build_report(tmp_path, from_step=STEPS[1]).main.cell(("dmc/walker-walk", 500), "PEBBLE")
    assert every_step.mean == pytest.approx((6.0 + 0.5 + 0.5) / 3)
    assert late.mean == pytest.approx(0.5)
