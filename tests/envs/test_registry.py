import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from reedrl.envs import canonical_task_name, list_tasks, make_env
from reedrl.envs.registry import _alias_table
from reedrl.errors import ConfigError, UnknownNameError


@pytest.mark.parametrize(
    ("alias", "canonical"),
    [
        ("walker-walk", "dmc/walker-walk"),
        ("dmc/walker-walk", "dmc/walker-walk"),
        ("walker_walk", "dmc/walker-walk"),  # B-Pref's spelling
        ("Cheetah-Run", "dmc/cheetah-run"),
        ("quadruped-walk", "dmc/quadruped-walk"),
        ("ball_in_cup-catch", "dmc/ball_in_cup-catch"),
        ("humanoid_cmu-stand", "dmc/humanoid_CMU-stand"),
        ("button-press", "metaworld/button-press-v3"),
        ("button-press-v3", "metaworld/button-press-v3"),
        ("metaworld/button-press", "metaworld/button-press-v3"),
        ("metaworld_sweep-into-v2", "metaworld/sweep-into-v3"),  # B-Pref's spelling
        (" drawer_open ", "metaworld/drawer-open-v3"),
        ("button-press-topdown", "metaworld/button-press-topdown-v3"),
    ],
)
def test_aliases_resolve_to_canonical_names(alias, canonical):
    assert canonical_task_name(alias) == canonical


def test_list_tasks_is_every_dmc_and_mt1_task_once():
    import metaworld
    from dm_control import suite

    tasks = list_tasks()
    expected = {f"dmc/{d}-{t}" for d, t in suite.ALL_TASKS} | {
        f"metaworld/{name}" for name in metaworld.MT1.ENV_NAMES
    } | {"toy/point-reach"}
    assert tasks == sorted(expected)
    assert len(tasks) == len(suite.ALL_TASKS) + 50 + 1
    for name in [
        "dmc/walker-walk",
        "dmc/cheetah-run",
        "dmc/quadruped-walk",
        "metaworld/door-open-v3",
    ]:
        assert name in tasks


def test_canonical_names_are_fixed_points_and_no_alias_is_ambiguous():
    assert [canonical_task_name(name) for name in list_tasks()] == list_tasks()
    _, ambiguous = _alias_table()
    assert ambiguous == {}


def test_unknown_name_lists_every_valid_choice_on_one_line():
    with pytest.raises(UnknownNameError) as info:
        canonical_task_name("walker-wlak")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("unknown task 'walker-wlak'; did you mean dmc/walker-walk")
    # Close matches come before the full list, and the full list names every task.
    assert message.index("dmc/walker-walk") < message.index("valid choices:")
    listed = message.split("valid choices: ", 1)[1].split("; ")[0].split(", ")
    assert message.endswith("; also gym/<gymnasium id> or a factory module:callable")
    assert listed == list_tasks()
    assert info.value.valid == list_tasks()


def test_unknown_name_without_close_match_still_lists_choices():
    with pytest.raises(
        UnknownNameError, match=r"^unknown task 'zzz'; valid choices: dmc/acrobot-swingup, "
    ):
        make_env("zzz", seed=0)


@pytest.mark.parametrize("seed", [-1, 2**32, 1.5, True, None, "0"])
def test_bad_seed_is_a_config_error_naming_the_field(seed):
    with pytest.raises(ConfigError, match="seed"):
        make_env("walker-walk", seed=seed)


@pytest.mark.parametrize("episode_length", [0, -5, 2.0, False])
def test_bad_episode_length_is_a_config_error_naming_the_field(episode_length):
    with pytest.raises(ConfigError, match="episode_length"):
        make_env("cheetah-run", seed=0, episode_length=episode_length)


def test_non_string_name_is_a_config_error():
    with pytest.raises(ConfigError, match="task"):
        canonical_task_name(3)


def test_fresh_process_imports_lazily_and_emits_no_warnings():
    """`import reedrl` must not import the simulators (MUJOCO_GL stays settable), and building
    and stepping one env of each suite under ``-W error`` raises no warning."""
    script = textwrap.dedent(
        """
        import sys
        import numpy as np
        import reedrl
        assert "dm_control" not in sys.modules and "metaworld" not in sys.modules
        from reedrl.envs import make_env
        for name in ["walker-walk", "button-press"]:
            env = make_env(name, seed=0, episode_length=3)
            env.reset(seed=1)
            for _ in range(3):
                env.step(np.zeros(env.action_space.shape, np.float32))
        print("ok")
        """
    )
    src = str(Path(__file__).resolve().parents[2] / "src")
    env = {"PYTHONPATH": src, "PATH": "/usr/bin:/bin"}  # no MUJOCO_GL, no DISPLAY
    result = subprocess.run(
        [sys.executable, "-W", "error", "-c", script],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
    assert result.stderr == ""
