"""A run records the machine of each sitting (start and every resume) in ``sittings.jsonl``, and
its summary names the machine that finished it, so run times from different CPUs (the sweeps
resume across sessions and machine kinds) are never read as if alike."""

import json

from reedrl.utils.machine import describe_machine
from tests.conftest import run_cli
from tests.experiments.test_run_clock import killed_after_first_checkpoint


def sittings(run):
    return [json.loads(line) for line in (run / "sittings.jsonl").read_text().splitlines()]


def test_each_sitting_records_its_machine_and_the_summary_names_the_last(tmp_path):
    run = killed_after_first_checkpoint(tmp_path, "moved")
    first = sittings(run)
    assert len(first) == 1 and first[0]["step"] == 0 and first[0]["resumed"] is False
    resumed = run_cli("train", "--resume", str(run), "--no-progress")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    records = sittings(run)
    assert len(records) == 2 and records[0] == first[0]
    checkpoint_step = int((run / "checkpoints" / "LATEST").read_text().strip().removeprefix("ckpt-"))
    assert records[1]["resumed"] is True and 0 < records[1]["step"] <= checkpoint_step
    here = describe_machine()
    for record in records:
        assert record["machine"]["cpu"] == here["cpu"] and record["machine"]["logical_cores"] == here["logical_cores"]
        assert record["machine"]["torch_threads"] == 1  # the CLI's --threads 1 (TINY)
        assert record["git_commit"] is None or len(record["git_commit"]) == 40
    summary = json.loads((run / "summary.json").read_text())
    assert summary["machine"] == records[-1]["machine"] and summary["sittings"] == 2


def test_a_run_resumed_without_a_sittings_file_counts_only_what_it_recorded(tmp_path):
    """Runs started before sittings were recorded have no file: the summary says how many
    sittings it saw, not a guess."""
    run = killed_after_first_checkpoint(tmp_path, "old")
    (run / "sittings.jsonl").unlink()
    assert run_cli("train", "--resume", str(run), "--no-progress").returncode == 0
    records = sittings(run)
    assert len(records) == 1 and records[0]["resumed"] is True
    assert json.loads((run / "summary.json").read_text())["sittings"] == 1
