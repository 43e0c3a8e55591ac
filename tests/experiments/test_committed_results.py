"""The committed CPU-protocol reports (cpu-mini, cpu-mini-spr) regenerate, file for file, from
the committed run logs."""

import shutil
import subprocess
from pathlib import Path

import pytest

from reedrl.interfaces.cli import main

REPO = Path(__file__).resolve().parents[2]
RESULTS = Path("benchmarks/results")  # relative: report.md names the runs folder as given
PROTOCOLS = ("cpu-mini", "cpu-mini-spr")
TEXT_SUFFIXES = {".md", ".csv", ".tex"}


def committed_text_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix in TEXT_SUFFIXES and p.name != "COMMAND.md")


def assert_regenerated(expected: list[Path], regenerated_dir: Path) -> None:
    """Each committed text file ``expected`` was written again, identically, into ``regenerated_dir``, and no other."""
    for path in expected:
        regenerated = regenerated_dir / path.name
        assert regenerated.is_file(), f"{path.name} was not regenerated"
        assert regenerated.read_text() == path.read_text(), f"{path} differs when regenerated from the committed runs"
    assert {p.name for p in committed_text_files(regenerated_dir)} == {p.name for p in expected}


@pytest.mark.parametrize("protocol", PROTOCOLS)
@pytest.mark.parametrize(
    "subdir, extra", [(".", []), ("from-10k", ["--from-step", "10000"]), ("final", ["--final-evaluation"])]
)
def test_cpu_protocol_tables_regenerate_identically(protocol, subdir, extra, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(REPO)
    results = RESULTS / protocol
    expected_dir = results / subdir
    if not (results / "runs").is_dir():
        pytest.skip(f"no committed {protocol} runs in this checkout")
    assert main(["report", str(results / "runs"), "--method-names", "derived", "--out", str(tmp_path), *extra]) == 0
    expected = committed_text_files(expected_dir)
    assert {p.name for p in expected} >= {
        "normalized_returns.md", "final_returns.csv", "stability.csv", "aggregates.csv", "probability_of_improvement.md",
        "performance_profiles.csv", "report.md",
    }
    assert_regenerated(expected, tmp_path)


@pytest.mark.parametrize(
    "subdir, extra", [(".", []), ("from-10k", ["--from-step", "10000"]), ("final", ["--final-evaluation"])]
)
def test_the_post_fix_view_of_cpu_mini_regenerates_from_its_listed_runs(subdir, extra, tmp_path, monkeypatch, capsys):
    """cpu-mini/post-fix/: the runs of both protocols made after the reset-update fix, listed
    in its RUNS file, each of them a committed log."""
    monkeypatch.chdir(REPO)
    view = RESULTS / "cpu-mini" / "post-fix"
    if not (view / "RUNS").is_file():
        pytest.skip("no committed cpu-mini post-fix view in this checkout")
    runs = (view / "RUNS").read_text().split()
    assert runs and all((Path(run) / "summary.json").is_file() for run in runs)
    assert main(["report", *runs, "--method-names", "derived", "--out", str(tmp_path), *extra]) == 0
    expected = committed_text_files(view / subdir)
    assert {"normalized_returns.md", "probability_of_improvement.md", "report.md"} <= {p.name for p in expected}
    assert_regenerated(expected, tmp_path)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_committed_run_logs_are_not_git_ignored(protocol):
    """The report script writes the logs under benchmarks/results/PROTOCOL/runs/; an ignore rule
    that matches them (`runs/` once did) leaves new runs out of a commit, and a clone then fails
    to regenerate the committed tables."""
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    logs = sorted(str(p.relative_to(REPO)) for p in (REPO / RESULTS / protocol / "runs").rglob("*") if p.is_file())
    if not logs:
        pytest.skip(f"no committed {protocol} runs in this checkout")
    # --no-index: test the ignore rules themselves, tracked files included.
    ignored = subprocess.run(
        ["git", "check-ignore", "--no-index", "--stdin"], cwd=REPO, input="\n".join(logs), capture_output=True, text=True
    ).stdout.split()
    assert ignored == [], f"{len(ignored)} run log(s) match an ignore rule, e.g. {ignored[:3]}"
