"""B-Pref synthetic teachers on hand-built reward arrays (SPEC.md "Synthetic teachers")."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from reedrl.errors import ConfigError, UnknownNameError
from reedrl.teachers import TEACHER_PRESETS, SyntheticTeacher, Teacher, TeacherConfig, make_teacher

# margin = 400 * 50 / 1000 = 20; eps = 0.25 gives an exactly representable threshold of 5.
MEAN_RETURN, SEGMENT, EPISODE = 400.0, 50, 1000


def teacher(name: str = "oracle", seed: int = 0, **overrides) -> SyntheticTeacher:
    return make_teacher(
        name, segment_length=SEGMENT, episode_length=EPISODE, seed=seed, **overrides
    )


def rows(*returns_per_step: list[float]) -> np.ndarray:
    return np.array(returns_per_step, dtype=np.float64)


def test_presets_match_spec() -> None:
    assert set(TEACHER_PRESETS) == {"oracle", "mistake", "noisy", "skip", "myopic", "equal"}
    oracle = TEACHER_PRESETS["oracle"]
    assert (oracle.beta, oracle.gamma, oracle.eps_mistake, oracle.eps_skip, oracle.eps_equal) == (
        -1,
        1,
        0,
        0,
        0,
    )
    assert TEACHER_PRESETS["mistake"].eps_mistake == 0.1
    assert TEACHER_PRESETS["noisy"].beta == 1.0
    assert TEACHER_PRESETS["skip"].eps_skip == 0.1
    assert TEACHER_PRESETS["myopic"].gamma == 0.9
    assert TEACHER_PRESETS["equal"].eps_equal == 0.1
    assert all(not cfg.bpref_double_eps for cfg in TEACHER_PRESETS.values())


def test_protocol_name_and_cost() -> None:
    t = teacher("myopic")
    assert isinstance(t, Teacher)
    assert t.name == "myopic" and t.costly is False
    assert t.config.gamma == 0.9


def test_thresholds_start_at_zero_and_follow_margin() -> None:
    t = teacher("skip")
    assert (t.thres_skip, t.thres_equal) == (0.0, 0.0)
    t.update_reference(mean_episode_return=512.0)
    margin = 512.0 * SEGMENT / EPISODE  # 25.6
    assert t.thres_skip == pytest.approx(margin * 0.1)
    assert t.thres_equal == 0.0
    e = teacher("equal")
    e.update_reference(mean_episode_return=512.0)
    assert (e.thres_skip, e.thres_equal) == (0.0, pytest.approx(2.56))
    # Later sessions multiply by eps once by default.
    e.update_reference(mean_episode_return=1000.0)
    assert e.thres_equal == pytest.approx(50.0 * 0.1)


def test_bpref_double_eps_switch() -> None:
    t = teacher("equal", bpref_double_eps=True, eps_skip=0.5)
    t.update_reference(mean_episode_return=MEAN_RETURN)  # first session: once
    assert (t.thres_skip, t.thres_equal) == (pytest.approx(10.0), pytest.approx(2.0))
    t.update_reference(mean_episode_return=MEAN_RETURN)  # afterwards: eps twice (B-Pref)
    assert (t.thres_skip, t.thres_equal) == (pytest.approx(5.0), pytest.approx(0.2))
    t.update_reference(mean_episode_return=MEAN_RETURN)
    assert t.thres_equal == pytest.approx(0.2)


def test_oracle_prefers_larger_return_and_ties_are_equal() -> None:
    t = teacher("oracle")
    first = rows([1, 2, 3], [0, 0, 0], [5, -5, 1], [-1, -1, -1])
    second = rows([0, 0, 5], [0, 0, 1], [0, 0, 1], [-4, 0, 0])
    y = t.label(first, second)
    assert y.dtype == np.float64 and y.shape == (4,)
    np.testing.assert_array_equal(y, [1.0, 0.0, 0.5, 1.0])


def test_skip_only_below_threshold() -> None:
    t = teacher("skip", eps_skip=0.25)
    # Before any reference nothing is skipped, even negative returns.
    assert not np.isnan(t.label(rows([-9.0] * 4), rows([-8.0] * 4))).any()
    t.update_reference(mean_episode_return=MEAN_RETURN)
    assert t.thres_skip == 5.0
    first = rows([1.0] * 4, [1.25] * 4, [0.0] * 4, [-1.0] * 4)  # returns 4, 5, 0, -4
    second = rows([0.5] * 4, [0.0] * 4, [2.0] * 4, [-2.0] * 4)  # returns 2, 0, 8, -8
    y = t.label(first, second)
    assert np.isnan(y[0]) and np.isnan(y[3])  # max 4 < 5 and max -4 < 5
    assert y[1] == 1.0  # max exactly at the threshold is kept
    assert y[2] == 0.0


def test_equal_inside_threshold_on_unweighted_returns() -> None:
    t = teacher("equal", eps_equal=0.25)
    t.update_reference(mean_episode_return=MEAN_RETURN)
    assert t.thres_equal == 5.0
    first = rows([4.0, 0.0], [5.0, 0.0], [0.0, 0.0])
    second = rows([0.0, 0.0], [0.0, 0.0], [0.0, 4.5])
    np.testing.assert_array_equal(t.label(first, second), [0.5, 1.0, 0.5])
    # Myopic weights decide the winner, but "equal" looks at unweighted returns.
    m = teacher("myopic", eps_equal=0.25)
    m.update_reference(mean_episode_return=MEAN_RETURN)
    assert m.label(rows([10.0, 0.0, 0.0]), rows([0.0, 0.0, 6.0]))[0] == 0.5  # |10 - 6| < 5


def test_myopic_weights_late_steps_more() -> None:
    oracle, myopic = teacher("oracle"), teacher("myopic")
    # Unweighted: 10 > 9, first wins. Weighted (0.81, 0.9, 1): 8.1 < 9, second wins.
    first, second = rows([10.0, 0.0, 0.0], [0.0, 0.0, 1.0]), rows([0.0, 0.0, 9.0], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(oracle.label(first, second), [1.0, 0.5])
    np.testing.assert_array_equal(myopic.label(first, second), [0.0, 1.0])


def test_myopic_matches_explicit_discounting() -> None:
    rng = np.random.default_rng(3)
    r1, r2 = rng.normal(size=(200, 7)), rng.normal(size=(200, 7))
    gamma = 0.7
    w1 = np.array([sum(gamma ** (6 - t) * row[t] for t in range(7)) for row in r1])
    w2 = np.array([sum(gamma ** (6 - t) * row[t] for t in range(7)) for row in r2])
    y = teacher("oracle", gamma=gamma).label(r1, r2)
    np.testing.assert_array_equal(y, (w1 > w2).astype(float))
    assert (y != teacher("oracle").label(r1, r2)).any()


@pytest.mark.parametrize("beta", [1.0, 2.5])
def test_noisy_frequencies_follow_sigmoid(beta: float) -> None:
    diffs = np.array([-2.0, -0.5, 0.25, 1.0, 3.0])
    repeats = 20_000
    first = np.repeat(diffs, repeats)[:, None] * np.array([[0.5, 0.5]])  # R1 = diff over 2 steps
    second = np.zeros_like(first)
    y = teacher("noisy", beta=beta).label(first, second).reshape(len(diffs), repeats)
    assert set(np.unique(y)) <= {0.0, 1.0}
    expected = 1.0 / (1.0 + np.exp(-beta * diffs))  # P(first preferred), SPEC.md item 4
    np.testing.assert_allclose(y.mean(axis=1), expected, atol=0.015)


def test_noisy_ties_are_equal_and_deterministic_betas() -> None:
    assert teacher("noisy").label(rows([1.0, 2.0]), rows([2.0, 1.0]))[0] == 0.5
    first, second = rows([0.1], [0.0], [3.0]), rows([0.0], [0.1], [2.0])
    for beta in (-1.0, math.inf):
        np.testing.assert_array_equal(
            teacher("noisy", beta=beta).label(first, second), [1.0, 0.0, 1.0]
        )


def test_mistake_flip_rate_and_flips_are_exact() -> None:
    rng = np.random.default_rng(0)
    r1, r2 = rng.normal(size=(40_000, 3)), rng.normal(size=(40_000, 3))
    clean = teacher("oracle").label(r1, r2)
    noisy = teacher("oracle", eps_mistake=0.2).label(r1, r2)
    flipped = noisy != clean
    np.testing.assert_array_equal(noisy[flipped], 1.0 - clean[flipped])
    assert abs(flipped.mean() - 0.2) < 0.01
    assert abs((teacher("mistake").label(r1, r2) != clean).mean() - 0.1) < 0.01


def test_equal_and_ties_override_mistake() -> None:
    t = teacher("oracle", eps_mistake=1.0, eps_equal=0.25)  # every non-equal label flips
    t.update_reference(mean_episode_return=MEAN_RETURN)
    first, second = rows([1.0], [9.0], [0.0], [3.0]), rows([0.0], [0.0], [9.0], [3.0])
    np.testing.assert_array_equal(t.label(first, second), [0.5, 0.0, 1.0, 0.5])


def test_skipped_queries_are_not_flipped_or_equal() -> None:
    t = teacher("skip", eps_skip=0.25, eps_equal=0.25, eps_mistake=1.0)
    t.update_reference(mean_episode_return=MEAN_RETURN)
    y = t.label(rows([1.0], [6.0]), rows([1.0], [0.0]))
    assert np.isnan(y[0]) and y[1] == 0.0


def test_determinism_per_seed() -> None:
    rng = np.random.default_rng(1)
    r1, r2 = rng.normal(size=(500, 4)), rng.normal(size=(500, 4))
    a = teacher("noisy", seed=7, eps_mistake=0.3).label(r1, r2)
    b = teacher("noisy", seed=7, eps_mistake=0.3).label(r1, r2)
    c = teacher("noisy", seed=8, eps_mistake=0.3).label(r1, r2)
    np.testing.assert_array_equal(a, b)
    assert (a != c).any()


def test_state_dict_roundtrip_continues_stream() -> None:
    rng = np.random.default_rng(2)
    batches = [(rng.normal(size=(300, 4)), rng.normal(size=(300, 4))) for _ in range(2)]
    original = teacher("noisy", seed=5, eps_mistake=0.2, eps_equal=0.1, bpref_double_eps=True)
    original.update_reference(mean_episode_return=MEAN_RETURN)
    original.label(*batches[0])
    state = json.loads(json.dumps(original.state_dict()))  # must survive JSON
    expected = original.label(*batches[1])
    original.update_reference(mean_episode_return=MEAN_RETURN)

    resumed = teacher("noisy", seed=123, eps_mistake=0.2, eps_equal=0.1, bpref_double_eps=True)
    resumed.load_state_dict(state)
    assert resumed.thres_equal == pytest.approx(2.0)
    np.testing.assert_array_equal(resumed.label(*batches[1]), expected)
    resumed.update_reference(mean_episode_return=MEAN_RETURN)  # the update count came along too
    assert resumed.thres_equal == original.thres_equal == pytest.approx(0.2)


def test_load_state_dict_rejects_incomplete_state() -> None:
    state = teacher().state_dict()
    del state["thres_equal"]
    with pytest.raises(ConfigError, match="thres_equal"):
        teacher().load_state_dict(state)


def test_unknown_names_and_options() -> None:
    with pytest.raises(
        UnknownNameError,
        match="unknown teacher 'sage'.*equal, mistake, myopic, noisy, oracle, skip",
    ):
        teacher("sage")
    with pytest.raises(ConfigError, match="eps_mistkae.*valid options: beta, gamma, eps_mistake"):
        teacher("oracle", eps_mistkae=0.1)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"gamma": 0.0}, "gamma"),
        ({"gamma": 1.5}, "gamma"),
        ({"gamma": math.nan}, "gamma"),
        ({"eps_mistake": -0.1}, "eps_mistake"),
        ({"eps_skip": 1.1}, "eps_skip"),
        ({"eps_equal": 2}, "eps_equal"),
        ({"beta": 0.0}, "beta"),
        ({"beta": -2.0}, "beta"),
        ({"beta": "1"}, "beta"),
        ({"bpref_double_eps": 1}, "bpref_double_eps"),
    ],
)
def test_invalid_scalars_name_the_field(overrides: dict, field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        teacher("oracle", **overrides)


@pytest.mark.parametrize(
    ("segment_length", "episode_length", "field"),
    [(0, 1000, "segment_length"), (51, 50, "segment_length"), (50, -1, "episode_length")],
)
def test_invalid_lengths_name_the_field(
    segment_length: int, episode_length: int, field: str
) -> None:
    with pytest.raises(ConfigError, match=field):
        make_teacher("oracle", segment_length=segment_length, episode_length=episode_length, seed=0)


def test_bad_inputs() -> None:
    t = teacher()
    with pytest.raises(ValueError, match=r"\(N, H\)"):
        t.label(np.zeros((3, 4)), np.zeros((3, 5)))
    with pytest.raises(ValueError, match="finite"):
        t.label(np.full((1, 2), np.nan), np.zeros((1, 2)))
    with pytest.raises(ConfigError, match="mean_episode_return"):
        t.update_reference(mean_episode_return=math.inf)
    with pytest.raises(ConfigError, match="seed"):
        SyntheticTeacher(TeacherConfig(), segment_length=50, episode_length=1000, seed=-1)
    assert t.label(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)
