"""The code reproduces every golden run's directory (issue 27: behaviour unchanged while the
code is reorganised), file for file, timing columns aside; see ``cases.py`` and ``make.py``."""

import warnings

import pytest

from tests.golden.cases import CASES
from tests.golden.make import (
    MACHINE_FREE,
    committed_files,
    files_at_commit,
    golden_commit,
    run_case,
)


def _differing(got: dict[str, str], expected: dict[str, str], skip: tuple[str, ...] = ()) -> list[str]:
    return sorted(file for file in set(got) | set(expected) if file not in skip and got.get(file) != expected.get(file))


@pytest.mark.parametrize("name", list(CASES))
def test_a_golden_run_is_reproduced_file_for_file(tmp_path, name):
    (tmp_path / "new").mkdir()
    got = run_case(name, tmp_path / "new")
    committed = committed_files(name)
    if not _differing(got, committed):
        return
    # The resolved settings are the same on every CPU: always the committed ones.
    assert not _differing(got, committed, skip=tuple(set(got) - set(MACHINE_FREE))), (
        f"{name}: config.json differs from tests/golden/expected/{name}.json (a new setting: add it there)")
    # Not the committed files: this CPU's kernels, or changed behaviour. The golden commit's own
    # code on this machine tells the two apart.
    commit = golden_commit(name)
    if commit is None:
        pytest.fail(f"{name}: {_differing(got, committed)} differ from tests/golden/expected/{name}.json "
                    "and there is no git history to rerun the golden commit's code on this machine")
    reference = files_at_commit(commit, name, tmp_path)
    differing = _differing(got, reference, skip=MACHINE_FREE)  # that commit may predate a setting
    assert not differing, (f"{name}: {differing} differ from what the golden commit {commit[:12]}'s code writes on this "
                           f"machine (python -m tests.golden.make {name} rewrites tests/golden/expected/ when a change "
                           "is meant to change results)")
    if _differing(reference, committed, skip=MACHINE_FREE):
        warnings.warn(f"{name}: this CPU's kernels do not reproduce the committed goldens; compared with commit "
                      f"{commit[:12]}'s code run here", stacklevel=1)
