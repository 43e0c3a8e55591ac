"""``reedrl report`` on synthetic run directories whose numbers are known by construction."""

import csv
import json
import math

import numpy as np
import pytest

from reedrl.errors import ConfigError, ReportError, RunDirectoryError, UnknownNameError
from reedrl.reports import stats as report_stats
from reedrl.reports.render import to_latex, to_markdown, write_report
from reedrl.reports.report import (
    build_report,
    discover_runs,
    format_feedback,
    method_name,
    missing_reference_note,
    probe_rank_correlation,
    probe_variance,
    standardised_probe_variance,
)
from reedrl.runs.presets import resolve_config
from tests.conftest import run_cli

STEPS = [10_000, 20_000, 30_000]
WALKER_SAC = [[100.0, 200.0, 400.0], [300.0, 200.0, 400.0]]  # two seeds
WALKER_REF = np.mean(WALKER_SAC, axis=0)  # [200, 200, 400]
PROBE = [[0.0, 1.0], [2.0, 1.0], [4.0, 1.0]]  # per-transition variances 8/3 and 0 -> 4/3
BUTTON_SPENT = 4900  # MetaWorld's 10k budget: 98 sessions of 50 fit in 500k steps


def write_run(root, name, config, returns, steps=STEPS, finished=True, probe=None, source=None, success=None,
              feedback_used=None):
    """A run directory as RunDirectory and the training loop write it (``feedback_used``: the
    summary's queries asked, the whole budget unless given)."""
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
        used = (config.pebble.feedback if config.learns_reward else 0) if feedback_used is None else feedback_used
        summary = {"task": config.task, "seed": config.seed, "wall_time_s": 360.0, "device": "cpu", "feedback_used": used}
        (path / "summary.json").write_text(json.dumps(summary))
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


def prefppo(task="walker-walk", seed=0, feedback=500, teacher="oracle", aux="none", **overrides):
    return resolve_config(task, algo="prefppo", aux=aux,
                          overrides={"seed": seed, "pebble.feedback": feedback, "pebble.teacher": teacher, **overrides})


def ppo(task="walker-walk", seed=0, **overrides):
    return resolve_config(task, algo="ppo", overrides={"seed": seed, **overrides})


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
    write_run(root, "mw/button-pebble-s0", pebble("button-press", feedback=10_000), [10.0, 20.0, 30.0], success=[0.0, 0.5, 1.0],
              feedback_used=BUTTON_SPENT)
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
    assert ("metaworld/button-press-v3", BUTTON_SPENT) in table.rows
    assert mean_row not in table.rows


def test_missing_reference_is_named_and_strict_makes_it_an_error(runs_dir, report, tmp_path):
    note = "no ground-truth SAC runs for task metaworld/button-press-v3: normalised returns for metaworld/button-press-v3 cannot be computed"
    assert report.missing_references == ["metaworld/button-press-v3"]
    assert note in report.notes
    assert report.main.text(("metaworld/button-press-v3", BUTTON_SPENT), "PEBBLE") == "n/a"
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
    row = ("dmc/walker-walk", 500, "oracle")
    assert [r for r in table.rows if r[:3] == row] == [
        (*row, "variance (paper)"), (*row, "standardised variance"), (*row, "rank correlation"),
    ]
    cell = table.cell((*row, "variance (paper)"), "PEBBLE")
    # seed 1's probe is twice seed 0's, so its variance is four times as large...
    assert cell.values == pytest.approx((4 / 3, 16 / 3))
    assert cell.mean == pytest.approx(10 / 3) and cell.n == 2
    # ...but not its standardised variance nor its rank correlation. Standardised, PROBE's
    # updates are [-1, 1], [1, -1], [1, -1]: each transition's variance is 1 - (1/3)^2 = 8/9;
    # the rank correlations of the two consecutive pairs are -1 and 1.
    assert table.cell((*row, "standardised variance"), "PEBBLE").values == pytest.approx((8 / 9, 8 / 9))
    assert table.cell((*row, "rank correlation"), "PEBBLE").values == pytest.approx((0.0, 0.0))
    assert table.bold == set()  # one method per row: nothing to compare
    assert any("without reward_probe.csv" in n and "sweep/walker-reed-s0" in n for n in report.notes)


def test_standardised_variance_and_rank_correlation_ignore_each_updates_scale_and_shift():
    rng = np.random.default_rng(0)
    predictions = rng.normal(size=(6, 40))
    rescaled = predictions.copy()
    rescaled[2] = 7.0 * rescaled[2] - 3.0  # one update's reward on another scale and shift
    rescaled[4] = 0.1 * rescaled[4] + 50.0
    assert standardised_probe_variance(rescaled) == pytest.approx(standardised_probe_variance(predictions), rel=1e-12)
    assert probe_rank_correlation(rescaled) == pytest.approx(probe_rank_correlation(predictions), rel=1e-12)
    assert probe_variance(rescaled) > 10 * probe_variance(predictions)  # the paper's number is not invariant


def test_standardised_variance_is_zero_for_updates_equal_up_to_scale_and_one_for_reversed_ones():
    # [0, 1, 2] and [0, 10, 20]: the same reward on two scales. Without the standardisation this
    # would be the raw variance, (0 + 4.5^2 + 9^2) / 3 = 33.75.
    scaled = np.array([[0.0, 1.0, 2.0], [0.0, 10.0, 20.0]])
    assert probe_variance(scaled) == pytest.approx(33.75)
    assert standardised_probe_variance(scaled) == pytest.approx(0.0, abs=1e-12)
    assert probe_rank_correlation(scaled) == pytest.approx(1.0)
    # reversed: z and -z average to 0 at each transition, leaving the mean of z^2 = 1
    reversed_ = np.array([[1.0, 2.0, 3.0], [30.0, 20.0, 10.0]])
    assert standardised_probe_variance(reversed_) == pytest.approx(1.0)
    assert probe_rank_correlation(reversed_) == pytest.approx(-1.0)


def test_rank_correlation_is_spearmans_averaged_over_consecutive_pairs():
    from scipy.stats import spearmanr

    # [1, 2, 3, 4] vs [1, 2, 4, 3]: 1 - 6 * 2 / (4 * 15) = 0.8; then [1, 2, 4, 3] vs itself: 1
    predictions = np.array([[1.0, 2.0, 3.0, 4.0], [10.0, 20.0, 40.0, 30.0], [0.1, 0.2, 0.4, 0.3]])
    assert probe_rank_correlation(predictions) == pytest.approx((0.8 + 1.0) / 2)
    rng = np.random.default_rng(1)
    tied = rng.integers(0, 5, size=(5, 30)).astype(float)  # ties get their average rank, as spearmanr
    expected = np.mean([spearmanr(tied[u], tied[u + 1]).statistic for u in range(4)])
    assert probe_rank_correlation(tied) == pytest.approx(expected)


def test_scale_free_stability_needs_two_transitions_and_no_constant_update():
    with pytest.raises(ConfigError, match="constant"):
        standardised_probe_variance(np.array([[1.0, 2.0], [3.0, 3.0]]))
    with pytest.raises(ConfigError, match="constant"):
        probe_rank_correlation(np.array([[1.0, 1.0], [3.0, 2.0]]))
    with pytest.raises(ConfigError, match="transitions >= 2"):
        standardised_probe_variance(np.array([[1.0], [2.0]]))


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
    assert list(panels) == [("dmc/walker-walk", 500), ("dmc/walker-walk", 50), ("metaworld/button-press-v3", BUTTON_SPENT)]
    for key in [("dmc/walker-walk", 500), ("dmc/walker-walk", 50)]:
        assert panels[key][0][0] == "SAC"
    pebble_500 = dict(panels[("dmc/walker-walk", 500)])["PEBBLE"]
    assert pebble_500.mean == pytest.approx(0.6 * WALKER_REF) and pebble_500.n == 2
    reed_500 = dict(panels[("dmc/walker-walk", 500)])["REED (contrastive)"]
    assert reed_500.steps.tolist() == STEPS  # only the steps both seeds have
    button = dict(panels[("metaworld/button-press-v3", BUTTON_SPENT)])["PEBBLE"]
    assert button.mean.tolist() == [0.0, 0.5, 1.0]


def test_write_report_creates_every_file(report, tmp_path):
    written = write_report(report, tmp_path)
    expected = [
        "normalized_returns.md", "normalized_returns.csv", "normalized_returns.tex", "teachers.md", "teachers.csv",
        "teachers.tex", "learning_curves.png", "learning_curves.pdf", "stability.png", "stability.pdf",
        "stability.csv", "reuse.png", "reuse.pdf", "aggregates.md", "aggregates.csv", "aggregates.tex",
        "aggregates.png", "aggregates.pdf", "probability_of_improvement.md", "probability_of_improvement.csv",
        "probability_of_improvement.tex", "performance_profiles.csv", "performance_profiles.png",
        "performance_profiles.pdf", "report.md",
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


def test_reward_trainer_combinations_are_named_as_the_paper_names_them():
    assert method_name(pebble(reward_trainer="surf").to_dict()) == "SURF"
    assert method_name(pebble(reward_trainer="mrn").to_dict()) == "MRN"
    assert method_name(pebble(reward_trainer="surf", bonus="rune").to_dict()) == "SURF + RUNE"
    assert method_name(pebble(aux="reed-contrastive", reward_trainer="surf").to_dict()) == "REED (contrastive) + SURF"
    combined = pebble(aux="reed-contrastive", reward_trainer="surf", bonus="rune").to_dict()
    assert method_name(combined) == "REED (contrastive) + SURF + RUNE"
    assert method_name(pebble(aux="reed-distillation", reward_trainer="mrn").to_dict()) == "REED (distillation) + MRN"
    assert method_name(pebble(reward_trainer="surf", **{"reward.network": "saf"}).to_dict()) == "SURF + SAF"
    pixels = pebble(aux="reed-contrastive", reward_trainer="surf").to_dict()
    pixels["reward"]["obs"] = "pixels"
    assert method_name(pixels) == "REED (contrastive) + SURF [pixels]"
    assert method_name(prefppo(aux="reed-contrastive", reward_trainer="surf", bonus="rune").to_dict()) == (
        "PrefPPO + contrastive REED + SURF + RUNE"
    )
    old = pebble().to_dict()
    del old["reward_trainer"]  # a config from before SURF and MRN
    assert method_name(old) == "PEBBLE"
    assert method_name(pebble(reward_trainer="bt").to_dict()) == "PEBBLE"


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
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    result = run_cli("report", str(runs_dir), "--out", str(blocker / "report"), timeout=120)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert lines[0].startswith(f"reedrl: error: --out {blocker / 'report'}: cannot create the report folder"), lines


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


def test_final_evaluation_scores_each_run_by_its_last_shared_evaluation(tmp_path):
    # A run that stopped early is scored at its own last evaluation, not at the reference's.
    write_run(tmp_path, "sac-s0", sac(seed=0), [10.0, 100.0, 100.0])
    write_run(tmp_path, "pebble-s0", pebble(seed=0), [60.0, 50.0, 80.0])
    write_run(tmp_path, "pebble-s1", pebble(seed=1), [60.0, 30.0], steps=STEPS[:2])
    final = build_report(tmp_path, final_evaluation=True)
    cell = final.main.cell(("dmc/walker-walk", 500), "PEBBLE")
    assert cell.n == 2 and cell.mean == pytest.approx((0.8 + 0.3) / 2)
    assert "at each run's final evaluation" in final.main.caption
    assert "final evaluation" not in build_report(tmp_path).main.caption


def test_final_evaluation_and_from_step_are_refused_together(tmp_path):
    write_run(tmp_path, "sac-s0", sac(seed=0), [10.0, 100.0, 100.0])
    with pytest.raises(ConfigError, match="--final-evaluation.*--from-step"):
        build_report(tmp_path, final_evaluation=True, from_step=STEPS[1])
    result = run_cli("report", str(tmp_path), "--final-evaluation", "--from-step", "10000")
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1 and "--from-step" in result.stderr


# --------------------------------------------------------------------------- rliable aggregates
def test_iqm_is_the_25_percent_trimmed_mean():
    from scipy.stats import trim_mean

    scores = np.array([8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0])
    assert report_stats.iqm(scores) == pytest.approx(4.5)  # the mean of 3, 4, 5, 6
    assert report_stats.iqm(scores) == pytest.approx(trim_mean(scores, 0.25))
    assert report_stats.iqm([0.0, 0.0, 1.0, 1.0, 100.0, -100.0]) == pytest.approx(0.5)  # outliers trimmed
    assert report_stats.aggregate_mean(scores) == pytest.approx(4.5)
    # (runs, tasks) as rliable: the IQM over every run of every task
    assert report_stats.iqm(scores.reshape(4, 2)) == pytest.approx(4.5)


def test_interval_estimates_are_seeded_percentile_bootstrap_intervals():
    scores = np.array([0.2, 0.5, 0.55, 0.6, 0.65, 0.7, 1.4])
    estimates = report_stats.interval_estimates(scores, ("a",), reps=2000)
    assert estimates["IQM"].estimate == pytest.approx(report_stats.iqm(scores))
    assert estimates["Mean"].estimate == pytest.approx(scores.mean())
    for interval in estimates.values():
        assert scores.min() <= interval.low < interval.estimate < interval.high <= scores.max()
    assert report_stats.interval_estimates(scores, ("a",), reps=2000) == estimates  # the same key: the same draws
    assert report_stats.interval_estimates(scores, ("b",), reps=2000) != estimates
    # the vectorised replicates are rliable's statistics of each resample
    from rliable import metrics

    samples = report_stats.stratified_resample(scores[:, None], 50, np.random.default_rng(0))
    assert report_stats._iqm_of_samples(samples) == pytest.approx([metrics.aggregate_iqm(x) for x in samples])
    assert report_stats._mean_of_samples(samples) == pytest.approx([metrics.aggregate_mean(x) for x in samples])
    single = report_stats.interval_estimates([0.3], ("a",))
    assert single["IQM"].estimate == 0.3 and not single["IQM"].has_interval


def test_probability_of_improvement_of_a_clearly_better_and_an_identical_method():
    rng = np.random.default_rng(0)
    baseline = rng.normal(0.5, 0.1, size=8)
    better = report_stats.probability_of_improvement(baseline + 1.0, baseline, ("better",))
    assert better.estimate == pytest.approx(1.0) and better.low > 0.5
    same = report_stats.probability_of_improvement(baseline, baseline, ("same",))
    assert same.estimate == pytest.approx(0.5) and same.low < 0.5 < same.high
    worse = report_stats.probability_of_improvement(baseline - 1.0, baseline, ("worse",))
    assert worse.estimate == pytest.approx(0.0) and worse.high < 0.5
    # overlapping scores with a tie: the Mann-Whitney U over the 3 x 2 pairs, ties counting 1/2
    x, y = np.array([1.0, 2.0, 3.0]), np.array([2.0, 0.0])
    assert report_stats.probability_of_improvement(x, y, ("x",)).estimate == pytest.approx((1 + 1.5 + 2) / 6)
    from rliable import metrics

    # each replicate is rliable's P(X > Y) of the resample its counts stand for
    counts_x = report_stats.stratified_counts(3, 1, 20, np.random.default_rng(1))
    counts_y = report_stats.stratified_counts(2, 1, 20, np.random.default_rng(2))
    assert counts_x.shape == (20, 3, 1) and np.all(counts_x.sum(axis=1) == 3)
    resampled = [(np.repeat(x, cx[:, 0])[:, None], np.repeat(y, cy[:, 0])[:, None]) for cx, cy in zip(counts_x, counts_y, strict=True)]
    assert report_stats._improvement_of_counts(x[:, None], y[:, None], counts_x, counts_y) == pytest.approx(
        [metrics.probability_of_improvement(a, b) for a, b in resampled])
    with pytest.raises(ConfigError, match="two runs"):
        report_stats.probability_of_improvement([1.0], y, ("x",))


def test_performance_profile_is_the_fraction_of_runs_above_tau():
    scores = np.array([0.1, 0.4, 0.4, 0.9])
    taus = np.array([0.0, 0.4, 0.5, 1.0])
    profile = report_stats.performance_profile(scores, taus, ("p",), reps=500)
    assert profile.fraction.tolist() == [1.0, 0.25, 0.25, 0.0]  # strictly above tau
    assert np.all(profile.low <= profile.fraction) and np.all(profile.fraction <= profile.high)
    from rliable import library

    rliable_profile, _ = library.create_performance_profile({"m": scores[:, None]}, taus, reps=10)
    assert profile.fraction.tolist() == pytest.approx(rliable_profile["m"].tolist())


def test_report_aggregates_compare_each_method_with_pebble(report):
    estimates, improvement = report.aggregates.estimates, report.aggregates.improvement
    condition = ("dmc/walker-walk", 500, "oracle")
    assert estimates.rows[:2] == [(*condition, "IQM"), (*condition, "Mean")]
    assert "SAC (reused PEBBLE)" not in estimates.columns  # as the main table
    # PEBBLE's seeds are 0.5 and 0.7: its mean is 0.6, resamples range over [0.5, 0.7]
    mean = estimates.cell((*condition, "Mean"), "PEBBLE")
    assert (mean.mean, mean.low, mean.high, mean.n) == (pytest.approx(0.6), pytest.approx(0.5), pytest.approx(0.7), 2)
    assert estimates.text((*condition, "Mean"), "PEBBLE") == "0.60 [0.50, 0.70]"
    assert estimates.text(("dmc/walker-walk", 50, "oracle", "IQM"), "PEBBLE") == "0.50 [n/a]"  # one seed
    # REED's 0.9 beats both PEBBLE seeds in every resample; PEBBLE itself and single seeds: n/a
    row = (*condition, "PEBBLE")
    assert improvement.text(row, "REED (contrastive)") == "1.00 [1.00, 1.00]"
    assert improvement.text(row, "PEBBLE") == "n/a"
    assert improvement.text(row, "My method") == "n/a"
    assert improvement.text(("dmc/walker-walk", 50, "oracle", "PEBBLE"), "REED (contrastive)") == "n/a"
    # button press has no reference, so no normalised returns to aggregate
    assert not any(r[0] == "metaworld/button-press-v3" for r in estimates.rows)


def test_aggregate_tables_are_written_and_reproducible(report, tmp_path):
    first, second = tmp_path / "a", tmp_path / "b"
    write_report(report, first, figures=False)
    write_report(build_report(report.roots), second, figures=False)
    text = (first / "report.md").read_text()
    assert "## Aggregate statistics (rliable)" in text and "### Probability of improvement over PEBBLE" in text
    assert "| dmc/walker-walk | 500 | oracle | PEBBLE | n/a | **" not in text  # no bold in interval tables
    with open(first / "probability_of_improvement.csv", newline="") as f:
        rows = {r["method"]: r for r in csv.DictReader(f) if r["feedback"] == "500" and r["teacher"] == "oracle"}
    assert (rows["REED (contrastive)"]["estimate"], rows["REED (contrastive)"]["ci_low"], rows["PEBBLE"]["estimate"]) == ("1.0", "1.0", "")
    with open(first / "performance_profiles.csv", newline="") as f:
        profile = [r for r in csv.DictReader(f) if r["method"] == "PEBBLE" and r["feedback"] == "500" and r["teacher"] == "oracle"]
    assert len(profile) == 101 and profile[0]["fraction"] == "1.0" and profile[-1]["fraction"] == "0.0"
    names = sorted(p.name for p in first.iterdir())
    assert {"aggregates.md", "aggregates.csv", "aggregates.tex", "performance_profiles.csv"} <= set(names)
    assert names == sorted(p.name for p in second.iterdir())
    for name in names:
        assert (first / name).read_bytes() == (second / name).read_bytes(), name


def test_a_labelled_plain_pebble_is_the_baseline(tmp_path):
    write_run(tmp_path, "sac-s0", sac(seed=0), [100.0, 100.0, 100.0])
    for seed in range(3):
        write_run(tmp_path, f"pebble-s{seed}", pebble(seed=seed, label="pebble"), [50.0 + seed] * 3)
        write_run(tmp_path, f"reed-s{seed}", pebble(seed=seed, aux="reed-contrastive", label="reed"), [40.0 + seed] * 3)
    report = build_report(tmp_path)
    row = ("dmc/walker-walk", 500, "oracle", "pebble")
    assert report.aggregates.improvement.rows == [row]
    assert report.aggregates.improvement.cell(row, "reed").mean == pytest.approx(0.0)


def test_reed_is_also_compared_with_pebble_on_the_saf_network(tmp_path):
    """PEBBLE + SAF (REED's reward network, no auxiliary task) is the architecture control: the
    methods on the SAF network get a second improvement row against it."""
    write_run(tmp_path, "sac-s0", sac(seed=0), [100.0, 100.0, 100.0])
    for seed in range(3):
        write_run(tmp_path, f"pebble-s{seed}", pebble(seed=seed), [60.0 + seed] * 3)
        write_run(tmp_path, f"saf-s{seed}", pebble(seed=seed, **{"reward.network": "saf"}), [30.0 + seed] * 3)
        write_run(tmp_path, f"reed-s{seed}", pebble(seed=seed, aux="reed-contrastive"), [45.0 + seed] * 3)
        write_run(tmp_path, f"rune-s{seed}", pebble(seed=seed, bonus="rune"), [50.0 + seed] * 3)
    report = build_report(tmp_path)
    improvement = report.aggregates.improvement
    control = ("dmc/walker-walk", 500, "oracle", "PEBBLE+SAF")
    assert improvement.rows == [("dmc/walker-walk", 500, "oracle", "PEBBLE"), control]
    assert improvement.cell(improvement.rows[0], "REED (contrastive)").mean == pytest.approx(0.0)  # below PEBBLE
    assert improvement.cell(control, "REED (contrastive)").mean == pytest.approx(1.0)  # above its control
    assert improvement.text(control, "PEBBLE+SAF") == "n/a"
    # PEBBLE and RUNE use the base network: PEBBLE + SAF is not their control
    assert improvement.cell(control, "PEBBLE") is None and improvement.cell(control, "PEBBLE+RUNE") is None
    out = tmp_path / "report"
    write_report(report, out)
    assert "### Probability of improvement over PEBBLE, and over PEBBLE+SAF for the methods on the SAF network" in (out / "report.md").read_text()


# --------------------------------------------------------------------------- feedback spent
def _set_config(path, **pebble_fields):
    """Edit a written run's config.json as another reedrl version would have written it."""
    meta = json.loads((path / "config.json").read_text())
    for key, value in pebble_fields.items():
        if value is None:
            meta["config"]["pebble"].pop(key, None)
        else:
            meta["config"]["pebble"][key] = value
    (path / "config.json").write_text(json.dumps(meta))


def test_runs_are_grouped_under_the_feedback_they_spent(tmp_path):
    write_run(tmp_path, "sac-s0", sac("button-press", seed=0), [10.0, 20.0, 40.0])
    # an older reedrl: configured 10k, the schedule spent 4.9k
    old = write_run(tmp_path, "old-s0", pebble("button-press", seed=0, feedback=10_000), [5.0, 10.0, 20.0], feedback_used=4900)
    _set_config(old, feedback=10_000, feedback_requested=None)
    # a newer one: the preset lowered pebble.feedback to 4.9k and kept the asked 10k
    new = write_run(tmp_path, "new-s1", pebble("button-press", seed=1, feedback=10_000), [5.0, 10.0, 20.0], feedback_used=4900)
    _set_config(new, feedback=4900, feedback_requested=10_000)
    # unfinished (no summary): stays under its configured budget
    unfinished = write_run(tmp_path, "old-s2", pebble("button-press", seed=2, feedback=10_000), [5.0, 10.0, 20.0], finished=False)
    _set_config(unfinished, feedback=10_000, feedback_requested=None)
    # a budget spent in full: no note
    small = pebble("button-press", seed=0, feedback=1000, **{"pebble.queries_per_session": 20})
    write_run(tmp_path, "small-s0", small, [5.0, 10.0, 20.0], feedback_used=1000)
    # a reuse run of the old run's reward follows its source
    source = {"reedrl_run": "0.1.0", "path": str(old), "config": json.loads((old / "config.json").read_text())["config"]}
    write_run(tmp_path, "reuse-s0", sac("button-press", seed=0, reward_from=str(old)), [8.0, 16.0, 32.0], source=source)

    report = build_report(tmp_path, include_unfinished=True)
    feedback = {r.name: (r.feedback, r.configured_feedback) for r in report.runs}
    assert feedback == {"sac-s0": (None, None), "old-s0": (4900, 10_000), "new-s1": (4900, 10_000),
                        "old-s2": (10_000, None), "small-s0": (1000, None), "reuse-s0": (4900, 10_000)}
    task = "metaworld/button-press-v3"
    assert [r for r in report.main.rows if r[0] == task] == [(task, 10_000), (task, 4900), (task, 1000)]
    assert report.main.cell((task, 4900), "PEBBLE").n == 2 and report.main.cell((task, 10_000), "PEBBLE").n == 1
    assert report.reuse.rows == [(task, 4900, "oracle", "PEBBLE")]
    notes = [n for n in report.notes if n.startswith("feedback:")]
    assert notes == [f"feedback: {task}, oracle teacher: configured 10k, 4.9k spent: grouped under 4.9k "
                     "(3 run(s) of PEBBLE, SAC (reused PEBBLE))"]


# --------------------------------------------------------------------------- config differences
def test_sac_seeds_are_compared_on_the_one_pebble_field_sac_reads(tmp_path):
    write_run(tmp_path, "seed-steps/sac-0", sac(seed=0), [1.0, 2.0, 3.0])
    write_run(tmp_path, "seed-steps/sac-1", sac(seed=1, **{"pebble.num_seed_steps": 2000}), [1.0, 2.0, 3.0])
    notes = build_report(tmp_path / "seed-steps").notes
    assert "SAC on dmc/walker-walk: its seeds' configs differ in pebble.num_seed_steps (averaged together anyway)" in notes
    write_run(tmp_path, "budget/sac-0", sac(seed=0), [1.0, 2.0, 3.0])
    write_run(tmp_path, "budget/sac-1", sac(seed=1, **{"pebble.feedback": 50}), [1.0, 2.0, 3.0])
    assert not any("configs differ" in n for n in build_report(tmp_path / "budget").notes)


# --------------------------------------------------------------------------- PrefPPO and its PPO reference
WALKER_PPO = [[50.0, 100.0, 150.0], [150.0, 100.0, 250.0]]  # two seeds
WALKER_PPO_REF = np.mean(WALKER_PPO, axis=0)  # [100, 100, 200]
# PrefPPO's two seeds, by hand: Eq. 6 is the mean over the steps of return / reference
PREFPPO_RETURNS = [[50.0, 80.0, 100.0], [70.0, 60.0, 140.0]]
PREFPPO_BY_PPO = [(0.5 + 0.8 + 0.5) / 3, (0.7 + 0.6 + 0.7) / 3]  # / [100, 100, 200]
PREFPPO_BY_SAC = [(0.25 + 0.4 + 0.25) / 3, (0.35 + 0.3 + 0.35) / 3]  # / [200, 200, 400]
PPO_NOTE = ("no ground-truth PPO runs for task dmc/cheetah-run: normalised returns of the PrefPPO methods for "
            "dmc/cheetah-run cannot be computed")


@pytest.fixture(scope="module")
def prefppo_dir(tmp_path_factory):
    """SAC and PEBBLE's methods beside PPO and PrefPPO's on walker; PrefPPO alone on cheetah."""
    root = tmp_path_factory.mktemp("prefppo-runs")
    for seed, returns in enumerate(WALKER_SAC):
        write_run(root, f"walker-sac-s{seed}", sac(seed=seed), returns)
    # seed 1's num_seed_steps differs: SAC reads it, PPO does not (no note)
    write_run(root, "walker-ppo-s0", ppo(seed=0), WALKER_PPO[0])
    write_run(root, "walker-ppo-s1", ppo(seed=1, **{"pebble.num_seed_steps": 2000}), WALKER_PPO[1])
    for seed, ratio in enumerate([0.5, 0.7]):
        write_run(root, f"walker-pebble-s{seed}", pebble(seed=seed), ratio * WALKER_REF)
    write_run(root, "walker-reed-s0", pebble(seed=0, aux="reed-contrastive"), 0.8 * WALKER_REF)
    write_run(root, "walker-pebble-f50-s0", pebble(seed=0, feedback=50), 0.5 * WALKER_REF)
    write_run(root, "walker-pebble-mistake-s0", pebble(seed=0, teacher="mistake"), 0.3 * WALKER_REF)
    for seed, returns in enumerate(PREFPPO_RETURNS):
        write_run(root, f"walker-prefppo-s{seed}", prefppo(seed=seed), returns)
        write_run(root, f"walker-prefppo-contrastive-s{seed}", prefppo(seed=seed, aux="reed-contrastive"), 0.9 * WALKER_PPO_REF)
    write_run(root, "walker-prefppo-distillation-s0", prefppo(seed=0, aux="reed-distillation"), 0.4 * WALKER_PPO_REF)
    write_run(root, "cheetah-prefppo-s0", prefppo("cheetah-run"), [10.0, 20.0, 30.0])
    return root


@pytest.fixture(scope="module")
def prefppo_report(prefppo_dir):
    return build_report(prefppo_dir)


def test_ppo_and_prefppo_method_names():
    assert method_name(ppo().to_dict()) == "PPO"
    assert method_name(ppo(label="Ground truth PPO").to_dict()) == "Ground truth PPO"
    assert method_name(prefppo().to_dict()) == "PrefPPO"
    assert method_name(prefppo(**{"reward.network": "saf"}).to_dict()) == "PrefPPO + SAF"
    assert method_name(prefppo(aux="reed-distillation").to_dict()) == "PrefPPO + distillation REED"
    assert method_name(prefppo(aux="reed-contrastive").to_dict()) == "PrefPPO + contrastive REED"
    assert method_name(prefppo(bonus="rune").to_dict()) == "PrefPPO + RUNE"
    assert method_name(prefppo(aux="reed-contrastive", bonus="rune").to_dict()) == "PrefPPO + contrastive REED + RUNE"
    assert method_name(prefppo(label="mine").to_dict()) == "mine"


def test_prefppo_is_normalised_by_ppo_in_a_table_of_its_own(prefppo_report):
    report = prefppo_report
    assert report.ppo_references["dmc/walker-walk"].mean.tolist() == WALKER_PPO_REF.tolist()
    table = report.main_prefppo
    assert table.columns == ["PrefPPO", "PrefPPO + distillation REED", "PrefPPO + contrastive REED"]
    assert table.rows == [("dmc/cheetah-run", 500), ("dmc/walker-walk", 500)]
    cell = table.cell(("dmc/walker-walk", 500), "PrefPPO")
    assert cell.values == pytest.approx(PREFPPO_BY_PPO) and cell.n == 2
    assert table.text(("dmc/walker-walk", 500), "PrefPPO") == "0.63 (0.05)"
    assert table.text(("dmc/walker-walk", 500), "PrefPPO + contrastive REED") == "0.90 (0.00)"
    assert (("dmc/walker-walk", 500), "PrefPPO + contrastive REED") in table.bold
    assert table.text(("dmc/cheetah-run", 500), "PrefPPO") == "n/a"
    assert "relative to PPO on the ground-truth reward" in table.caption
    # PEBBLE's table keeps PEBBLE's methods, normalised by SAC as before
    assert report.main.columns == ["PEBBLE", "REED (contrastive)"]
    assert report.main.cell(("dmc/walker-walk", 500), "PEBBLE").values == pytest.approx((0.5, 0.7))
    assert not any(r[0] == "dmc/cheetah-run" for r in report.main.rows)
    assert report.missing_references == []  # cheetah's runs are PrefPPO's: SAC is not needed there
    assert not any("configs differ" in n for n in report.notes)  # PPO does not read pebble.num_seed_steps


def test_prefppo_can_be_normalised_by_sac_instead(prefppo_dir):
    report = build_report(prefppo_dir, prefppo_reference="sac")
    cell = report.main_prefppo.cell(("dmc/walker-walk", 500), "PrefPPO")
    assert cell.values == pytest.approx(PREFPPO_BY_SAC)
    assert "relative to SAC on the ground-truth reward" in report.main_prefppo.caption
    assert report.missing_references == ["dmc/cheetah-run"] and report.missing_ppo_references == []
    assert missing_reference_note("dmc/cheetah-run") in report.notes and PPO_NOTE not in report.notes
    assert report.main.cell(("dmc/walker-walk", 500), "PEBBLE").values == pytest.approx((0.5, 0.7))
    with pytest.raises(UnknownNameError, match="PrefPPO reference 'td3'; valid choices: ppo, sac"):
        build_report(prefppo_dir, prefppo_reference="td3")


def test_missing_ppo_reference_is_noted_and_strict_makes_it_an_error(prefppo_dir, prefppo_report, tmp_path):
    assert prefppo_report.missing_ppo_references == ["dmc/cheetah-run"]
    assert PPO_NOTE in prefppo_report.notes
    with pytest.raises(ReportError, match="no ground-truth PPO runs for task dmc/cheetah-run"):
        build_report(prefppo_dir, strict=True)
    write_report(prefppo_report, tmp_path, figures=False)
    assert PPO_NOTE in (tmp_path / "normalized_returns_prefppo.md").read_text()
    text = (tmp_path / "report.md").read_text()
    assert "## Normalised returns of PrefPPO" in text and PPO_NOTE in text
    assert "References of PrefPPO (PPO on the ground-truth reward):" in text and "- dmc/cheetah-run: **missing**" in text


def test_the_prefppo_table_is_written_only_with_prefppo_runs(report, prefppo_report, tmp_path):
    assert report.main_prefppo is None and report.ppo_references == {}
    write_report(report, tmp_path / "pebble", figures=False)
    assert not list((tmp_path / "pebble").glob("normalized_returns_prefppo.*"))
    assert "PrefPPO" not in (tmp_path / "pebble" / "report.md").read_text()
    written = write_report(prefppo_report, tmp_path / "both")  # with the figures: two references, two baselines
    for suffix in ("md", "csv", "tex"):
        assert tmp_path / "both" / f"normalized_returns_prefppo.{suffix}" in written
    with open(tmp_path / "both" / "normalized_returns_prefppo.csv", newline="") as f:
        rows = {(r["task"], r["method"]): r for r in csv.DictReader(f)}
    assert float(rows[("dmc/walker-walk", "PrefPPO")]["mean"]) == pytest.approx(np.mean(PREFPPO_BY_PPO))
    assert {method for _, method in rows} == {"PrefPPO", "PrefPPO + distillation REED", "PrefPPO + contrastive REED"}
    assert (tmp_path / "both" / "learning_curves.png").stat().st_size > 0


def test_prefppo_is_compared_with_prefppo_and_pebble_with_pebble(prefppo_report):
    estimates, improvement = prefppo_report.aggregates.estimates, prefppo_report.aggregates.improvement
    condition = ("dmc/walker-walk", 500, "oracle")
    assert [r for r in improvement.rows if r[:3] == condition] == [(*condition, "PEBBLE"), (*condition, "PrefPPO")]
    pebble_row, prefppo_row = (*condition, "PEBBLE"), (*condition, "PrefPPO")
    assert improvement.cell(pebble_row, "PrefPPO + contrastive REED") is None  # not over PEBBLE
    assert improvement.cell(prefppo_row, "REED (contrastive)") is None
    # contrastive REED's 0.9 beats both PrefPPO seeds (0.6, 0.67) in every resample
    assert improvement.text(prefppo_row, "PrefPPO + contrastive REED") == "1.00 [1.00, 1.00]"
    assert improvement.text(prefppo_row, "PrefPPO + distillation REED") == "n/a"  # one seed
    mean = estimates.cell((*condition, "Mean"), "PrefPPO")  # the same per-run scores as the table
    assert (mean.mean, mean.low, mean.high) == pytest.approx((np.mean(PREFPPO_BY_PPO), *PREFPPO_BY_PPO))
    # cheetah: no PPO reference, nothing to aggregate; a PEBBLE condition without PrefPPO gets no PrefPPO note
    assert not any(r[0] == "dmc/cheetah-run" for r in estimates.rows)
    assert not any("no single PrefPPO" in n for n in prefppo_report.notes)


def test_final_returns_and_learning_curves_have_ppo_beside_prefppo(prefppo_report):
    table = prefppo_report.final
    assert table.columns[:2] == ["SAC", "PPO"]
    ppo_final = float(np.mean([r[-1] for r in WALKER_PPO]))
    for feedback in (50, 500):
        assert table.cell(("dmc/walker-walk", feedback), "PPO").mean == pytest.approx(ppo_final)
    assert table.cell(("dmc/walker-walk", 500), "PrefPPO").mean == pytest.approx(np.mean([r[-1] for r in PREFPPO_RETURNS]))
    assert "SAC and PPO (PrefPPO's reference)" in table.caption
    panels = prefppo_report.learning_curves()
    walker = [name for name, _ in panels[("dmc/walker-walk", 500)]]
    assert walker == ["SAC", "PPO", "PEBBLE", "REED (contrastive)", "PrefPPO", "PrefPPO + distillation REED",
                      "PrefPPO + contrastive REED"]
    assert dict(panels[("dmc/walker-walk", 500)])["PPO"].mean.tolist() == WALKER_PPO_REF.tolist()
    assert [name for name, _ in panels[("dmc/walker-walk", 50)]] == ["SAC", "PEBBLE"]  # no PrefPPO: no PPO line
    assert [name for name, _ in panels[("dmc/cheetah-run", 500)]] == ["PrefPPO"]


def test_per_teacher_table_bolds_each_family_apart(prefppo_report):
    table = prefppo_report.by_teacher
    bold = {row[2] for row, column in table.bold if row[:2] == ("dmc/walker-walk", 500) and column == "oracle"}
    assert bold == {"REED (contrastive)", "PrefPPO + contrastive REED"}


def test_derived_method_names_replace_sweep_labels_and_keep_distinct_methods_apart(tmp_path):
    # A sweep labels each run with its method key; --method-names derived reports the paper's names.
    write_run(tmp_path, "sac-s0", sac(seed=0), [1.0, 2.0, 3.0])
    write_run(tmp_path, "combo-s0", pebble(aux="reed-contrastive", reward_trainer="surf", bonus="rune",
                                           label="reed-contrastive-surf-rune"), [1.0, 1.5, 2.0])
    write_run(tmp_path, "mrn-s0", pebble(reward_trainer="mrn", label="mrn"), [1.0, 1.5, 2.0])
    write_run(tmp_path, "mrn-fast-s0", pebble(reward_trainer="mrn", label="mrn-fast"), [1.0, 1.5, 2.0])
    assert sorted(build_report(tmp_path).method_names()) == ["mrn", "mrn-fast", "reed-contrastive-surf-rune"]
    derived = build_report(tmp_path, method_names="derived")
    # Two labels with one derived name stay two methods, each named with its label.
    assert derived.method_names() == ["REED (contrastive) + SURF + RUNE", "MRN [mrn-fast]", "MRN [mrn]"]
    with pytest.raises(UnknownNameError, match="valid choices: derived, label"):
        build_report(tmp_path, method_names="keys")
    result = run_cli("report", str(tmp_path), "--method-names", "derived", "--out", str(tmp_path / "out"), timeout=120)
    assert result.returncode == 0, result.stderr
    assert "REED (contrastive) + SURF + RUNE" in (tmp_path / "out" / "normalized_returns.md").read_text()


def test_runs_of_several_folders_and_run_directories_are_reported_together(tmp_path):
    """``reedrl report A B RUN ...``: the SAC reference of one sweep normalises the PEBBLE runs of
    another, a run directory given itself is one run, and a run reached twice counts once."""
    first, second = tmp_path / "first", tmp_path / "second"
    for seed, returns in enumerate(WALKER_SAC):
        write_run(first, f"walker-sac-s{seed}", sac(seed=seed), returns)
    write_run(first, "walker-pebble-s0", pebble(seed=0), 0.5 * WALKER_REF)  # left out: not given
    later = [write_run(second, f"walker-pebble-s{seed}", pebble(seed=seed), ratio * WALKER_REF)
             for seed, ratio in enumerate([0.6, 0.8])]
    report = build_report([*sorted(first.glob("walker-sac-*")), second, later[0]])
    assert report.roots == (first / "walker-sac-s0", first / "walker-sac-s1", second, later[0])
    assert sorted(r.name for r in report.runs) == sorted(
        [str(first / "walker-sac-s0"), str(first / "walker-sac-s1"), str(later[0]), str(later[1])])
    assert report.main.text(("dmc/walker-walk", 500), "PEBBLE") == "0.70 (0.14)"
    assert not any("same method, condition and seed" in note for note in report.notes)
    single = build_report(second)  # one folder: names relative to it, as before
    assert sorted(r.name for r in single.runs) == ["walker-pebble-s0", "walker-pebble-s1"]
    with pytest.raises(RunDirectoryError, match="no such directory"):
        build_report([first, tmp_path / "missing"])


def test_the_cli_reports_several_folders_and_needs_out_for_them(tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    for seed, returns in enumerate(WALKER_SAC):
        write_run(first, f"walker-sac-s{seed}", sac(seed=seed), returns)
    write_run(second, "walker-pebble-s0", pebble(seed=0), 0.5 * WALKER_REF)
    refused = run_cli("report", str(first), str(second))
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1 and "--out" in refused.stderr, refused.stderr
    done = run_cli("report", str(first), str(second), "--out", str(tmp_path / "both"))
    assert done.returncode == 0, done.stderr
    text = (tmp_path / "both" / "report.md").read_text()
    assert text.startswith(f"# reedrl report: {first}, {second}\n") and "3 runs: 2 ground-truth SAC, 1 learned-reward" in text
    runs = [*sorted(first.iterdir()), *sorted(second.iterdir())]
    many = run_cli("report", *map(str, runs), str(second), "--out", str(tmp_path / "many"))
    assert many.returncode == 0, many.stderr
    assert (tmp_path / "many" / "report.md").read_text().startswith(f"# reedrl report: 4 folders and run directories under {tmp_path}\n")
