"""Writing a :class:`~reedrl.reports.report.Report`: its tables as Markdown, CSV and LaTeX,
the figures (:mod:`reedrl.reports.figures`) and ``report.md``, which collects them."""

from __future__ import annotations

import csv
import math
import os
from collections import Counter
from collections.abc import Collection
from pathlib import Path

import numpy as np

from reedrl.errors import ReportError
from reedrl.reports.report import (
    MISSING_REFERENCE_PREFIX,
    PPO_REFERENCE_METHOD,
    Aggregates,
    Report,
    Table,
    format_feedback,
    missing_reference_note,
    prefppo_methods,
    task_key,
)


def _row_labels(row: tuple) -> list[str]:
    return ["" if v is None and i > 0 else (format_feedback(v) if isinstance(v, int) else str(v)) for i, v in enumerate(row)]


def _display_rows(table: Table) -> list[list[str]]:
    """Row labels with the leading values a row shares with the one above blanked (the paper's
    multirow look); the last label is always shown."""
    shown, previous = [], None
    for row in table.rows:
        labels = _row_labels(row)
        out = list(labels)
        if previous is not None:
            for i in range(len(labels) - 1):
                if labels[i] != previous[i]:
                    break
                out[i] = ""
        previous = labels
        shown.append(out)
    return shown


def to_markdown(table: Table, counts: bool = False) -> str:
    """The table as GitHub Markdown (best cells **bold**); ``counts``: seeds per cell instead."""
    header = [f.capitalize() for f in table.row_fields] + table.columns
    lines = ["| " + " | ".join(_md_escape(h) for h in header) + " |", "|" + "---|" * len(header)]
    for row, labels in zip(table.rows, _display_rows(table), strict=True):
        cells = []
        for column in table.columns:
            cell = table.cell(row, column)
            if counts:
                cells.append(str(cell.n) if cell is not None and not cell.summary else "-" if cell is None else "")
                continue
            text = table.text(row, column)
            cells.append(f"**{text}**" if (row, column) in table.bold else text)
        lines.append("| " + " | ".join([_md_escape(v) for v in labels] + cells) + " |")
    return "\n".join(lines) + "\n"


def _md_escape(text: str) -> str:
    return text.replace("|", "\\|")


_LATEX_SPECIAL = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}",
                  "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "\\": r"\textbackslash{}"}


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def to_latex(table: Table) -> str:
    """The table as a booktabs ``tabular`` (best cells ``\\textbf``); needs ``\\usepackage{booktabs}``."""
    spec = "l" * len(table.row_fields) + "c" * len(table.columns)
    header = [f.capitalize() for f in table.row_fields] + table.columns
    lines = [
        f"% {table.title}. {table.caption}",
        "% needs \\usepackage{booktabs}",
        f"\\begin{{tabular}}{{{spec}}}",
        "\\toprule",
        " & ".join(_latex_escape(h) for h in header) + " \\\\",
        "\\midrule",
    ]
    for i, (row, labels) in enumerate(zip(table.rows, _display_rows(table), strict=True)):
        if i > 0 and labels[0]:  # a new task (or the Mean row): a rule, as the paper's tables
            lines.append("\\midrule")
        cells = []
        for column in table.columns:
            text = _latex_escape(table.text(row, column))
            cells.append(f"\\textbf{{{text}}}" if (row, column) in table.bold else text)
        lines.append(" & ".join([_latex_escape(v) for v in labels] + cells) + " \\\\")
    lines += ["\\bottomrule", "\\end{tabular}"]
    return "\n".join(lines) + "\n"


def _number(value: float) -> str:
    return "" if math.isnan(value) else repr(value)


def write_csv(table: Table, path: Path) -> None:
    """One line per cell: the row fields, the fixed fields, the column, then mean, sd, n, bold,
    or for an interval table (``table.intervals``) estimate, ci_low, ci_high, n."""
    values = ["estimate", "ci_low", "ci_high", "n"] if table.intervals else ["mean", "sd", "n", "bold"]
    fields = [*table.row_fields, *table.fixed, table.column_field, *values]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(fields)
        for row in table.rows:
            for column in table.columns:
                cell = table.cell(row, column)
                if cell is None:
                    continue
                labels = [*("" if v is None else v for v in row), *table.fixed.values(), column]
                if table.intervals:
                    writer.writerow([*labels, _number(cell.mean), _number(cell.low), _number(cell.high), cell.n])
                    continue
                writer.writerow([*labels, _number(cell.mean), _number(cell.sd), cell.n, int((row, column) in table.bold)])


def write_profiles_csv(aggregates: Aggregates, path: Path) -> None:
    """The performance profiles, one line per (condition, method, tau): the fraction of runs
    above tau and its 95% band (empty without one: a single seed)."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "feedback", "teacher", "method", "tau", "fraction", "ci_low", "ci_high"])
        for (task, feedback, teacher), methods in aggregates.profiles.items():
            for method, profile in methods.items():
                for i, tau in enumerate(profile.taus):
                    writer.writerow([task, "" if feedback is None else feedback, teacher or "", method, repr(float(tau)),
                                     repr(float(profile.fraction[i])), _number(float(profile.low[i])), _number(float(profile.high[i]))])


def _write_table(table: Table, out: Path, stem: str) -> list[Path]:
    paths = [out / f"{stem}.md", out / f"{stem}.csv", out / f"{stem}.tex"]
    paths[0].write_text(f"# {table.title}\n\n{table.caption}\n\n{to_markdown(table)}")
    write_csv(table, paths[1])
    paths[2].write_text(to_latex(table))
    return paths


def _describe_roots(roots: tuple[Path, ...]) -> str:
    """The report's title: its folders as given, or for more than three their count and the
    folder they share (each run is named by its path in the tables and notes)."""
    if len(roots) <= 3:
        return ", ".join(map(str, roots))
    try:
        common = os.path.commonpath([str(r) for r in roots]) or "."
    except ValueError:  # absolute and relative paths mixed
        return f"{len(roots)} folders and run directories"
    return f"{len(roots)} folders and run directories under {common}"


def render_markdown(report: Report, figures: dict[str, list[Path]]) -> str:
    """``report.md``: the tables, links to the figures, the references and the notes."""
    runs = report.runs
    kinds = Counter(r.kind for r in runs)
    ppo = sum(r.kind == "reference" and r.algo == "ppo" for r in runs)
    # the PPO count only where there are PPO runs: a report without them reads as before
    ground_truth = f"{kinds['reference'] - ppo} ground-truth SAC, " + (f"{ppo} ground-truth PPO, " if ppo else "")
    lines = [
        f"# reedrl report: {_describe_roots(report.roots)}",
        "",
        f"{len(runs)} runs: {ground_truth}{kinds['learned']} learned-reward, "
        f"{kinds['reuse']} reward-reuse; tasks: {', '.join(sorted({r.task for r in runs}, key=task_key))}; "
        f"teachers: {', '.join(str(t) for t in report.teachers) or '-'}.",
        "",
    ]
    missing_notes = [note for note in report.notes if note.startswith(MISSING_REFERENCE_PREFIX)]
    if missing_notes:
        lines += ["**Notes** (see the end of this report):", "", *(f"- {note}" for note in missing_notes), ""]
    # PEBBLE's table is left out of report.md (not of the files) only where PrefPPO's stands alone
    if report.main.rows or report.main_prefppo is None:
        lines += ["## Normalised returns", "", report.main.caption, "", to_markdown(report.main)]
    for task in report.missing_references:
        lines += [f"*{missing_reference_note(task)}.*", ""]
    if report.main.rows:
        lines += ["Seeds per cell:", "", to_markdown(report.main, counts=True)]
    if report.references or report.missing_references or not (report.ppo_references or report.missing_ppo_references):
        lines += _reference_lines("References (SAC on the ground-truth reward):", report.references, report.missing_references)
    if report.main_prefppo is not None:
        lines += ["## Normalised returns of PrefPPO", "", report.main_prefppo.caption, "", to_markdown(report.main_prefppo)]
        for task in report.missing_ppo_references:
            lines += [f"*{missing_reference_note(task, PPO_REFERENCE_METHOD)}.*", ""]
        if report.main_prefppo.rows:
            lines += ["Seeds per cell:", "", to_markdown(report.main_prefppo, counts=True)]
    if report.ppo_references or report.missing_ppo_references:
        used = " (not used: PrefPPO is normalised by SAC)" if report.prefppo_reference != "ppo" else ""
        lines += _reference_lines(f"References of PrefPPO (PPO on the ground-truth reward){used}:",
                                  report.ppo_references, report.missing_ppo_references)
    if report.final.rows:
        lines += ["## Final returns", "", report.final.caption, "", to_markdown(report.final),
                  "Seeds per cell:", "", to_markdown(report.final, counts=True)]
    if report.by_teacher is not None:
        lines += ["## Normalised returns per teacher", "", report.by_teacher.caption, "", to_markdown(report.by_teacher),
                  "Seeds per cell:", "", to_markdown(report.by_teacher, counts=True)]
    if report.aggregates is not None:
        lines += aggregate_lines(report.aggregates, figures, prefppo_methods(report.runs))
    for title, key in (("Learning curves", "learning_curves"), ("Reward stability", "stability"), ("Reward reuse", "reuse")):
        table = {"stability": report.stability, "reuse": report.reuse}.get(key)
        if key != "learning_curves" and table is None:
            continue
        lines += [f"## {title}", ""]
        if key == "learning_curves":
            ppo_line = "; PPO on the ground truth in the panels of PrefPPO's methods" if report.ppo_references else ""
            lines += [f"Mean and s.d. over seeds with the {report.teacher} teacher; SAC on the ground truth in every panel of "
                      f"its task{ppo_line}; MetaWorld panels plot the success rate.", ""]
        if table is not None:
            lines += [table.caption, "", to_markdown(table), "Seeds per cell:", "", to_markdown(table, counts=True)]
        for path in figures.get(key, []):
            if path.suffix == ".png":
                lines += [f"![{title}]({path.name})", ""]
        if figures.get(key):
            lines += ["Files: " + ", ".join(f"[{p.name}]({p.name})" for p in figures[key]), ""]
    lines += provenance_lines(report)
    lines += ["## Notes", ""]
    lines += [f"- {note}" for note in report.notes] or ["- none"]
    return "\n".join(lines) + "\n"


def _reference_lines(title: str, references: dict, missing: list[str]) -> list[str]:
    lines = [title, ""]
    lines += [f"- {task}: {curve.n} seed(s), {curve.steps.size} evaluation steps" for task, curve in sorted(references.items())]
    lines += [f"- {task}: **missing**" for task in missing]
    return [*lines, ""]


def aggregate_lines(aggregates: Aggregates, figures: dict[str, list[Path]], prefppo: Collection[str] = ()) -> list[str]:
    """``report.md``'s section of the rliable statistics: both tables, the profiles' figure.
    ``prefppo``: PrefPPO's methods (:func:`~reedrl.reports.report.prefppo_methods`), whose
    baseline is PrefPPO."""
    lines = ["## Aggregate statistics (rliable)", "", aggregates.estimates.caption, "", to_markdown(aggregates.estimates),
             "Seeds per cell:", "", to_markdown(aggregates.estimates, counts=True)]
    for path in figures.get("aggregates", []):
        if path.suffix == ".png":
            lines += [f"![Aggregate statistics]({path.name})", ""]
    if aggregates.improvement.rows:
        families = {row[3] in prefppo for row in aggregates.improvement.rows}
        over = " and ".join(name for name, family in (("PEBBLE", False), ("PrefPPO", True)) if family in families)
        controls = sorted({row[3] for row in aggregates.control_rows})
        if controls:
            over += f", and over {' / '.join(controls)} for the methods on the SAF network"
        lines += [f"### Probability of improvement over {over}", "", aggregates.improvement.caption, "",
                  to_markdown(aggregates.improvement)]
    lines += ["### Performance profiles", "",
              "Per condition, the fraction of runs whose normalised return is above tau, with 95% stratified bootstrap bands "
              "(rliable's score distributions); a curve lying above another throughout is better at every threshold.", ""]
    for path in figures.get("performance_profiles", []):
        if path.suffix == ".png":
            lines += [f"![Performance profiles]({path.name})", ""]
    files = figures.get("aggregates", []) + figures.get("performance_profiles", [])
    if files:
        lines += ["Files: " + ", ".join(f"[{p.name}]({p.name})" for p in files), ""]
    return lines


def provenance_lines(report: Report) -> list[str]:
    """Where the numbers come from: commits, devices and the compute the runs took."""
    commits = Counter((run.git_commit or "unknown")[:12] for run in report.runs)
    devices = Counter(run.device or "unknown" for run in report.runs)
    times = [run.wall_time_s for run in report.runs if run.wall_time_s is not None]
    lines = ["## Provenance", ""]
    lines.append("- reedrl commits: " + ", ".join(f"`{c}` ({n} runs)" for c, n in commits.most_common()))
    lines.append("- devices: " + ", ".join(f"{d} ({n} runs)" for d, n in devices.most_common()))
    if times:
        lines.append(
            f"- run time: {sum(times) / 3600:.2f} h summed over {len(times)} finished runs "
            f"(median {float(np.median(times)) / 60:.1f} min, longest {max(times) / 60:.1f} min)"
        )
    return [*lines, ""]


def write_report(report: Report, out: Path, figures: bool = True) -> list[Path]:
    """Write every table (Markdown, CSV, LaTeX), the figures and ``report.md`` into ``out``."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a parent that is a file, read-only, ...
        raise ReportError(f"--out {out}: cannot create the report folder there ({exc.strerror or exc})") from None
    written = _write_table(report.main, out, "normalized_returns")
    if report.main_prefppo is not None:
        written += _write_table(report.main_prefppo, out, "normalized_returns_prefppo")
    written += _write_table(report.final, out, "final_returns")
    if report.missing_references:
        path = out / "normalized_returns.md"
        path.write_text(path.read_text() + "\n" + "".join(f"*{missing_reference_note(t)}.*\n" for t in report.missing_references))
    if report.main_prefppo is not None and report.missing_ppo_references:
        path = out / "normalized_returns_prefppo.md"
        notes = "".join(f"*{missing_reference_note(t, PPO_REFERENCE_METHOD)}.*\n" for t in report.missing_ppo_references)
        path.write_text(path.read_text() + "\n" + notes)
    if report.by_teacher is not None:
        written += _write_table(report.by_teacher, out, "teachers")
    figure_paths: dict[str, list[Path]] = {}
    if report.stability is not None:
        write_csv(report.stability, out / "stability.csv")
        written.append(out / "stability.csv")
        figure_paths["stability"] = [out / "stability.csv"]
    if report.reuse is not None:
        written += _write_table(report.reuse, out, "reuse")
    aggregates = report.aggregates
    if aggregates is not None:
        tables = _write_table(aggregates.estimates, out, "aggregates")
        if aggregates.improvement.rows:
            tables += _write_table(aggregates.improvement, out, "probability_of_improvement")
        written += tables
        figure_paths["aggregates"] = tables
        write_profiles_csv(aggregates, out / "performance_profiles.csv")
        written.append(out / "performance_profiles.csv")
        figure_paths["performance_profiles"] = [out / "performance_profiles.csv"]
    if figures:
        from reedrl.reports import figures as report_figures

        figure_paths["learning_curves"] = report_figures.plot_learning_curves(report, out / "learning_curves")
        if report.stability is not None:
            figure_paths["stability"] = report_figures.plot_stability(report, out / "stability") + figure_paths["stability"]
        if report.reuse is not None:
            figure_paths["reuse"] = report_figures.plot_reuse(report, out / "reuse")
        if aggregates is not None:
            figure_paths["aggregates"] = report_figures.plot_aggregates(report, out / "aggregates") + figure_paths["aggregates"]
            figure_paths["performance_profiles"] = (
                report_figures.plot_profiles(report, out / "performance_profiles") + figure_paths["performance_profiles"]
            )
        written += [p for key in ("learning_curves", "stability", "reuse", "aggregates", "performance_profiles")
                    for p in figure_paths.get(key, []) if p.suffix in (".png", ".pdf")]
    (out / "report.md").write_text(render_markdown(report, figure_paths))
    written.append(out / "report.md")
    return written
