"""The code reproduces every golden run's directory (issue 27: behaviour unchanged while the
code is reorganised), file for file, timing columns aside; see ``cases.py``."""

import json

import pytest

from tests.golden.cases import CASES
from tests.golden.make import GOLDEN_DIR, run_case


@pytest.mark.parametrize("name", list(CASES))
def test_a_golden_run_is_reproduced_file_for_file(tmp_path, name):
    golden = json.loads((GOLDEN_DIR / f"{name}.json").read_text())
    got = run_case(name, tmp_path)
    assert sorted(got) == sorted(golden), "the run directory's files differ"
    differing = [file for file in golden if got[file] != golden[file]]
    assert not differing, f"{name}: {differing} differ from tests/golden/expected/{name}.json (python -m tests.golden.make {name} rewrites it)"
