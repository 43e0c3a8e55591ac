"""Every config field is documented where it is defined, and the CLI's flags that set a field
show that docstring as their help (issue 27, item 5)."""

import dataclasses
import typing

from reedrl.interfaces.cli import _parser
from reedrl.runs.config import RunConfig, field_docstring


def leaf_keys(cls=RunConfig, prefix=""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from leaf_keys(hints[f.name], f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}"


def test_every_config_field_has_a_docstring():
    keys = list(leaf_keys())
    assert len(keys) > 100
    assert [key for key in keys if not field_docstring(key)] == []
    assert field_docstring("pebble.feedback").startswith("Total query budget")


def test_flags_that_set_a_field_take_its_docstring_as_help():
    train = next(a for a in _parser()._subparsers._group_actions[0].choices.items() if a[0] == "train")[1]
    helps = {action.dest: action.help for action in train._actions}
    for dest, key in (("feedback", "pebble.feedback"), ("steps", "steps"), ("seed", "seed"), ("device", "device"),
                      ("reward_obs", "reward.obs")):
        assert helps[dest].replace("%%", "%").startswith(field_docstring(key)), dest
        assert f"[{key}" in helps[dest]
