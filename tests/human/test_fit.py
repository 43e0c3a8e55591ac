"""Teacher fit: answers simulated from known B-Pref teachers give their scalars back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from reedrl.human.fit import fit_teacher
from reedrl.teachers.synthetic import SyntheticTeacher, TeacherConfig

H = 10


def simulated(config: TeacherConfig, n: int = 600, seed: int = 0, left_bias: float = 0.0, thres_equal: float = 0.0):
    """``n`` answers of a synthetic teacher as a person would give them on the page: random
    left/right placement; ``left_bias``: share of decided answers turned into "left"."""
    rng = np.random.default_rng(seed)
    r1 = rng.normal(0, 0.3, (n, H))
    r2 = rng.normal(0, 0.3, (n, H))
    teacher = SyntheticTeacher(config, segment_length=H, episode_length=100, seed=seed)
    teacher._thres_equal = thres_equal  # as update_reference would set it
    labels = teacher.label(r1, r2)
    swapped = rng.random(n) < 0.5
    rows = []
    for i in range(n):
        if labels[i] == 0.5:
            choice = "equal"
        else:
            first_on_left = not swapped[i]
            choice = "left" if (labels[i] == 1.0) == first_on_left else "right"
            if left_bias and rng.random() < left_bias:
                choice = "left"
        left, right = (r2[i], r1[i]) if swapped[i] else (r1[i], r2[i])
        rows.append({"choice": choice, "rewards_left": left, "rewards_right": right, "labeller": "sim"})
    return rows


def test_the_oracle_is_fitted_as_deterministic_without_mistakes_or_bias() -> None:
    fit = fit_teacher(simulated(TeacherConfig()))
    assert fit.beta > 50 and fit.eps_mistake == 0.0 and fit.gamma == 1.0
    assert abs(fit.position_bias) <= 0.25 and fit.agreement_with_oracle == 1.0
    assert fit.overrides()["eps_mistake"] == 0.0


def test_a_mistake_teacher_gives_its_mistake_rate_back() -> None:
    fit = fit_teacher(simulated(TeacherConfig(eps_mistake=0.2), n=800))
    assert fit.eps_mistake == pytest.approx(0.2, abs=0.05)
    assert fit.agreement_with_oracle == pytest.approx(0.8, abs=0.04)


def test_a_noisy_teacher_gives_its_beta_back() -> None:
    fit = fit_teacher(simulated(TeacherConfig(beta=2.0), n=800))
    assert 1.2 < fit.beta < 3.5 and fit.eps_mistake <= 0.05


def test_a_myopic_teacher_gives_a_gamma_below_one() -> None:
    fit = fit_teacher(simulated(TeacherConfig(gamma=0.8), n=800))
    assert fit.gamma == pytest.approx(0.8, abs=0.1)


def test_the_equal_threshold_and_a_left_bias_are_found() -> None:
    fit = fit_teacher(simulated(TeacherConfig(), n=800, thres_equal=0.3, left_bias=0.3), margin=1.0)
    assert fit.thres_equal == pytest.approx(0.3, abs=0.05) and fit.eps_equal == pytest.approx(0.3, abs=0.05)
    assert fit.position_bias > 0.5 and fit.left_share > 0.6
    plain = fit_teacher(simulated(TeacherConfig(), n=800))
    assert plain.thres_equal < 1e-6 or math.isclose(plain.thres_equal, 0.0, abs_tol=1e-6)


def write_labels_to_log(run_dir, store) -> None:
    """The store's labels into the run's preference log, as the trainer would have appended them."""
    from reedrl.data.preferences import PreferenceDataset
    from tests.human.helpers import LENGTH

    log = PreferenceDataset.create(run_dir.preferences_path, 2, 2, LENGTH)
    for query_id in store.answered():
        pair, _ = store.pair(query_id)
        log.append(pair, np.array([store.label(query_id)]), step=0, session=0, teacher="human")
    log.close()


def test_teacher_fit_from_the_cli_on_a_labelled_store(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from reedrl.interfaces.cli import main
    from reedrl.runs.config import RunConfig
    from reedrl.runs.rundir import RunDirectory
    from tests.human.helpers import make_store, oracle_choice

    config = RunConfig(task="toy/point-reach", steps=1000)
    run_dir = RunDirectory.create(tmp_path / "run", config)
    store = make_store(run_dir.path, queries=12)
    while (shown := store.next_query("alice")) is not None:
        store.answer(shown.query_id, "alice", oracle_choice(store, shown.query_id), f"client-{shown.query_id}-fit")
    write_labels_to_log(run_dir, store)
    assert main(["preferences", str(run_dir.path), "--teacher-fit", "--export", str(tmp_path / "labels.npz")]) == 0
    out = capsys.readouterr().out
    assert "alice" in out and "pebble.teacher_overrides=" in out
    fits = json.loads((run_dir.path / "human" / "teacher_fit.json").read_text())
    assert fits[0]["labeller"] == "alice" and fits[0]["agreement_with_oracle"] == 1.0
    exported = np.load(tmp_path / "labels.npz")
    assert exported["labellers"].tolist() == ["alice"] * 12
    assert (exported["answer_ms"] != exported["answer_ms"]).all()  # no timings given by this script: nan
    assert set(exported["first_shown_left"].tolist()) == {0, 1}


def test_a_mistake_rate_has_a_bootstrap_interval_that_holds_the_true_rate() -> None:
    """Issue 30: ``--teacher-fit`` with 95% bootstrap intervals; a mistake teacher's known rate
    lies inside its interval, and fewer answers give a wider one."""
    from reedrl.human.fit import bootstrap_intervals

    many = simulated(TeacherConfig(eps_mistake=0.2), n=400, seed=1)
    low, high = bootstrap_intervals(many, resamples=100, seed=0)["eps_mistake"]
    assert low <= 0.2 <= high and high - low < 0.2
    few = simulated(TeacherConfig(eps_mistake=0.2), n=40, seed=1)
    few_low, few_high = bootstrap_intervals(few, resamples=100, seed=0)["eps_mistake"]
    assert few_high - few_low > high - low
    assert bootstrap_intervals(many, resamples=100, seed=0) == bootstrap_intervals(many, resamples=100, seed=0)


def test_a_fit_from_fewer_than_twenty_answers_warns(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from reedrl.interfaces.cli import main
    from reedrl.runs.config import RunConfig
    from reedrl.runs.rundir import RunDirectory
    from tests.human.helpers import make_store, oracle_choice

    run_dir = RunDirectory.create(tmp_path / "run", RunConfig(task="toy/point-reach", steps=1000))
    store = make_store(run_dir.path, queries=3)
    while (shown := store.next_query("alice")) is not None:
        store.answer(shown.query_id, "alice", oracle_choice(store, shown.query_id), f"client-{shown.query_id}-few")
    write_labels_to_log(run_dir, store)
    assert main(["preferences", str(run_dir.path), "--teacher-fit"]) == 0
    captured = capsys.readouterr()
    assert "warning: alice: a fit from 3 answers (fewer than 20) says little" in captured.err
    assert "95% interval" in captured.out
    fits = json.loads((run_dir.path / "human" / "teacher_fit.json").read_text())
    assert set(fits[0]["intervals"]) == {"eps_mistake", "beta", "agreement_with_oracle"}
