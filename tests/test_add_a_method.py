"""The "add a method" tutorial (docs/add-a-method.md) runs as written: its Python blocks, in
order, in a fresh process (its registrations must not leak into other tests)."""

import re
import subprocess
import sys
from pathlib import Path

from tests.conftest import cli_env

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "add-a-method.md"


def test_the_tutorials_code_runs_and_trains_with_its_methods():
    blocks = re.findall(r"```python\n(.*?)```", TUTORIAL.read_text(), flags=re.S)
    assert len(blocks) >= 3, "the tutorial lost its code"
    code = "\n".join(blocks) + "\nprint('TUTORIAL-OK', run.path)\n"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=cli_env(), timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "TUTORIAL-OK" in done.stdout
    run_path = Path(done.stdout.split("TUTORIAL-OK", 1)[1].strip())
    sessions = (run_path / "sessions.csv").read_text().splitlines()
    header = sessions[0].split(",")
    skipped = [row.split(",")[header.index("patient/skipped")] for row in sessions[1:]]
    assert skipped[0] == "0.0" and len(skipped) >= 2  # the trainer ran: it trained on the first 20 pairs
