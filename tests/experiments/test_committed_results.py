"""The committed CPU-protocol reports (cpu-mini, cpu-mini-spr) regenerate, file for file, from
the committed run logs."""

from pathlib import Path

import pytest

from reedrl.interfaces.cli import main

REPO = Path(__file__).resolve().parents[2]
RESULTS = Path("benchmarks/results")  # relative: report.md names the runs folder as given
PROTOCOLS = ("cpu-mini", "cpu-mini-spr")
TEXT_SUFFIXES = {".md", ".csv", ".tex"}


def committed_text_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix in TEXT_SUFFIXES and p.name != "COMMAND.md")


@pytest.mark.parametrize("protocol", PROTOCOLS)
@pytest.mark.parametrize("subdir, extra", [(".", []), ("from-10k", ["--from-step", "10000"])])
def test_cpu_protocol_tables_regenerate_identically(protocol, subdir, extra, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(REPO)
    results = RESULTS / protocol
    expected_dir = results / subdir
    if not (results / "runs").is_dir():
        pytest.skip(f"no committed {protocol} runs in this checkout")
    assert main(["report", str(results / "runs"), "--out", str(tmp_path), *extra]) == 0
    expected = committed_text_files(expected_dir)
    assert {p.name for p in expected} >= {
        "normalized_returns.md", "final_returns.csv", "stability.csv", "aggregates.csv", "probability_of_improvement.md",
        "performance_profiles.csv", "report.md",
    }
    for path in expected:
        regenerated = tmp_path / path.name
        assert regenerated.is_file(), f"{path.name} was not regenerated"
        assert regenerated.read_text() == path.read_text(), f"{path} differs when regenerated from the committed runs"
    assert {p.name for p in committed_text_files(tmp_path)} == {p.name for p in expected}
