"""The report's figures (matplotlib, Agg backend): learning curves, reward stability, reuse,
the rliable statistics and performance profiles.

Each ``plot_*`` function takes a :class:`reedrl.reports.report.Report` and a path stem and
writes ``STEM.png`` and ``STEM.pdf``; it returns the paths written. The numbers come from the
report's pure functions, so the figures show exactly what the tables are computed from.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, never a display (servers, CI)

import matplotlib.pyplot as plt  # noqa: E402  (after the backend choice)
import numpy as np  # noqa: E402

from reedrl.reports.report import (  # noqa: E402
    STABILITY_METRICS,
    Cell,
    Curve,
    Report,
    format_feedback,
    prefppo_methods,
)

FORMATS = ("png", "pdf")
PANEL_SIZE = (4.0, 3.0)  # inches per panel
REFERENCE_STYLE = {"color": "black", "linestyle": "--"}
"""SAC on the ground truth."""
PPO_REFERENCE_STYLE = {"color": "dimgrey", "linestyle": ":"}
"""PPO on the ground truth (PrefPPO's reference): told apart from SAC where both are drawn."""


def _colours(report: Report) -> dict[str, tuple]:
    """One colour per method, the same in every panel and figure (a joint curve in the reuse
    figure takes its method's colour)."""
    names = report.method_names()
    cmap = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
    colours = {name: cmap(i % cmap.N) for i, name in enumerate(names)}
    colours.update({f"{name} (joint)": colour for name, colour in colours.items()})
    return colours


def _grid(count: int, columns: int) -> tuple[plt.Figure, np.ndarray]:
    columns = max(1, min(columns, count))
    rows = max(1, math.ceil(count / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(PANEL_SIZE[0] * columns, PANEL_SIZE[1] * rows), squeeze=False)
    for ax in axes.flat[count:]:
        ax.set_visible(False)
    return fig, axes


def _save(fig: plt.Figure, stem: Path) -> list[Path]:
    paths = []
    for suffix in FORMATS:
        path = stem.with_suffix(f".{suffix}")
        # no creation date in the PDF: a regenerated figure is the same file
        metadata = {"CreationDate": None} if suffix == "pdf" else None
        fig.savefig(path, bbox_inches="tight", dpi=120, metadata=metadata)
        paths.append(path)
    plt.close(fig)
    return paths


def _legend(fig: plt.Figure, axes: np.ndarray) -> None:
    handles, labels = {}, {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
            labels.setdefault(label, label)
    if handles:
        fig.legend(list(handles.values()), list(labels), loc="lower center", ncol=min(len(handles), 4),
                   bbox_to_anchor=(0.5, -0.02), frameon=False)
        fig.tight_layout(rect=(0, 0.06 + 0.03 * (len(handles) // 4), 1, 1))
    else:
        fig.tight_layout()


def _plot_lines(ax: plt.Axes, lines: list[tuple[str, Curve]], colours: dict[str, tuple], references: dict[str, dict]) -> None:
    for name, curve in lines:
        style = dict(references[name]) if name in references else {"color": colours.get(name)}
        ax.plot(curve.steps, curve.mean, label=name, **style)
        if curve.n > 1:
            ax.fill_between(curve.steps, curve.mean - curve.sd, curve.mean + curve.sd, alpha=0.2, color=style["color"], linewidth=0)


def _panel_axes(ax: plt.Axes, task: str, title: str) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("success rate" if task.startswith("metaworld/") else "eval return")
    ax.grid(alpha=0.3)


def _reference_styles(report: Report) -> dict[str, dict]:
    """The ground-truth lines' styles by their method name (a label, where the runs have one)."""
    styles: dict[str, dict] = {}
    for run in report.runs:
        if run.kind == "reference":
            styles.setdefault(run.method, PPO_REFERENCE_STYLE if run.algo == "ppo" else REFERENCE_STYLE)
    return styles


def plot_learning_curves(report: Report, stem: Path) -> list[Path]:
    """One panel per (task, feedback): each method's mean and s.d. band over seeds, with SAC on
    the ground truth (dashed) in every panel of its task and PPO (dotted) in those of PrefPPO's
    methods; MetaWorld panels plot success rate. Tasks with only ground-truth runs get a panel
    of their own."""
    panels = report.learning_curves()
    references = _reference_styles(report)
    colours = _colours(report)
    # one row per task, its feedback amounts left to right (the paper's learning-curve figures)
    rows: dict[str, list[tuple]] = {}
    for key in panels:
        rows.setdefault(key[0], []).append(key)
    if not rows:  # only reuse runs: nothing to draw here (the reuse figure has them)
        fig, ax = plt.subplots(figsize=PANEL_SIZE)
        ax.text(0.5, 0.5, "no learned-reward or SAC runs", ha="center", va="center")
        ax.set_axis_off()
        return _save(fig, stem)
    columns = max(len(keys) for keys in rows.values())
    fig, axes = plt.subplots(len(rows), columns, figsize=(PANEL_SIZE[0] * columns, PANEL_SIZE[1] * len(rows)), squeeze=False)
    for i, keys in enumerate(rows.values()):
        for j in range(columns):
            ax = axes[i, j]
            if j >= len(keys):
                ax.set_visible(False)
                continue
            task, feedback = keys[j]
            _plot_lines(ax, panels[keys[j]], colours, references)
            _panel_axes(ax, task, task if feedback is None else f"{task}, feedback {format_feedback(feedback)}")
    fig.suptitle(f"Learning curves ({report.teacher} teacher)" if report.teacher else "Learning curves")
    _legend(fig, axes)
    return _save(fig, stem)


def plot_stability(report: Report, stem: Path) -> list[Path]:
    """Reward stability: one row of panels per measure (the paper's variance, the standardised
    variance, the rank correlation of consecutive updates), one column per (task, feedback);
    bars of each method's mean over seeds (s.d. as error bars), grouped by teacher."""
    table = report.stability
    assert table is not None
    metrics = [label for label, _, _ in STABILITY_METRICS if any(row[3] == label for row in table.rows)]
    higher = {label: high for label, _, high in STABILITY_METRICS}
    panels: dict[tuple, dict[str | None, None]] = {}
    for row in table.rows:
        panels.setdefault(row[:2], {})[row[2]] = None  # the teachers of each panel, in order
    colours = _colours(report)
    columns = len(panels)
    fig, axes = plt.subplots(len(metrics), columns, figsize=(PANEL_SIZE[0] * columns, PANEL_SIZE[1] * len(metrics)), squeeze=False)
    width = 0.8 / max(1, len(table.columns))
    for i, metric in enumerate(metrics):
        for j, ((task, feedback), teachers) in enumerate(panels.items()):
            ax = axes[i, j]
            rows = [(task, feedback, teacher, metric) for teacher in teachers]
            x = np.arange(len(rows))
            for k, method in enumerate(table.columns):
                cells = [table.cell(row, method) for row in rows]
                means = [c.mean if c is not None else np.nan for c in cells]
                sds = [c.sd if c is not None and not math.isnan(c.sd) else 0.0 for c in cells]
                ax.bar(x + (k - (len(table.columns) - 1) / 2) * width, means, width, yerr=sds, capsize=2,
                       label=method, color=colours[method])
            ax.set_xticks(x, [str(teacher) for teacher in teachers])
            ax.set_title(f"{task}, feedback {format_feedback(feedback)}", fontsize=9)
            ax.set_xlabel("teacher")
            ax.set_ylabel(f"{metric} ({'higher' if higher[metric] else 'lower'} is stabler)", fontsize=8)
            ax.grid(alpha=0.3, axis="y")
    fig.suptitle("Reward stability across reward updates")
    _legend(fig, axes)
    return _save(fig, stem)


def _condition_title(condition: tuple) -> str:
    task, feedback, teacher = condition
    return f"{task}, feedback {format_feedback(feedback)}, {teacher}"


def _plot_intervals(
    ax: plt.Axes, cells: list[tuple[str, Cell | None]], colours: dict[str, tuple], labels: list[str] | None = None
) -> None:
    """Horizontal intervals (rliable's interval-estimate plot): one line per method, top down,
    coloured by method and named by ``labels`` (default: the method)."""
    for y, (method, cell) in enumerate(reversed(cells)):
        if cell is None or not cell.available:
            continue
        if not (math.isnan(cell.low) or math.isnan(cell.high)):
            ax.plot([cell.low, cell.high], [y, y], color=colours[method], linewidth=6, alpha=0.5, solid_capstyle="butt")
        ax.plot([cell.mean], [y], marker="|", markersize=14, color="black")
    names = [method for method, _ in cells] if labels is None else labels
    ax.set_yticks(range(len(cells)), list(reversed(names)), fontsize=8)
    ax.set_ylim(-0.7, len(cells) - 0.3)
    ax.grid(alpha=0.3, axis="x")


def plot_aggregates(report: Report, stem: Path) -> list[Path]:
    """The rliable statistics: one row per condition, with the IQM and the mean of the
    normalised return and the probability of improvement over PEBBLE (over PrefPPO for
    PrefPPO's methods), each method's point estimate (black tick) and 95% bootstrap interval
    (bar)."""
    aggregates = report.aggregates
    assert aggregates is not None
    estimates, improvement = aggregates.estimates, aggregates.improvement
    conditions = list(aggregates.profiles)
    colours = _colours(report)
    prefppo = prefppo_methods(report.runs)
    height = 0.8 + 0.35 * len(estimates.columns)  # inches per condition: a line per method
    fig, axes = plt.subplots(len(conditions), 3, figsize=(PANEL_SIZE[0] * 3, height * len(conditions)), squeeze=False)
    for i, condition in enumerate(conditions):
        methods = list(aggregates.profiles[condition])
        for j, statistic in enumerate(("IQM", "Mean")):
            ax = axes[i, j]
            _plot_intervals(ax, [(m, estimates.cell((*condition, statistic), m)) for m in methods], colours)
            ax.set_title(f"{statistic}: {_condition_title(condition)}", fontsize=8)
            ax.set_xlabel("normalised return (Eq. 6)")
        ax = axes[i, 2]
        rows = [r for r in improvement.rows if r[:3] == condition]
        if not rows:
            baseline = "PrefPPO" if set(methods) <= prefppo else "PEBBLE"
            ax.text(0.5, 0.5, f"no {baseline} runs to compare with", ha="center", va="center", fontsize=8)
            ax.set_axis_off()
            continue
        # one baseline row per family (PEBBLE, PrefPPO), each holding its family's methods, and
        # the architecture control's row (PEBBLE+SAF) holding the methods on the SAF network
        others = [(m, row) for row in rows for m in methods if m != row[3] and improvement.cell(row, m) is not None]
        labels = [f"{m} vs {row[3]}" for m, row in others] if len(rows) > 1 else None
        _plot_intervals(ax, [(m, improvement.cell(row, m)) for m, row in others], colours, labels)
        ax.axvline(0.5, color="grey", linestyle="--", linewidth=1)
        ax.set_xlim(0, 1)
        ax.set_title(f"P(method > {' / '.join(row[3] for row in rows)})", fontsize=8)
        ax.set_xlabel("probability of improvement")
    fig.suptitle("Aggregate statistics with 95% stratified bootstrap intervals (rliable)")
    fig.tight_layout()
    return _save(fig, stem)


def plot_profiles(report: Report, stem: Path) -> list[Path]:
    """Performance profiles: per condition, each method's fraction of runs with a normalised
    return above tau (steps), with its 95% bootstrap band."""
    aggregates = report.aggregates
    assert aggregates is not None
    colours = _colours(report)
    fig, axes = _grid(len(aggregates.profiles), 3)
    for ax, (condition, profiles) in zip(axes.flat, aggregates.profiles.items(), strict=False):
        for method, profile in profiles.items():
            ax.step(profile.taus, profile.fraction, where="post", label=method, color=colours[method])
            if not np.all(np.isnan(profile.low)):
                ax.fill_between(profile.taus, profile.low, profile.high, step="post", alpha=0.15, color=colours[method], linewidth=0)
        ax.set_title(_condition_title(condition), fontsize=9)
        ax.set_xlabel("normalised return tau (Eq. 6)")
        ax.set_ylabel("fraction of runs above tau")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    fig.suptitle("Performance profiles")
    _legend(fig, axes)
    return _save(fig, stem)


def plot_reuse(report: Report, stem: Path) -> list[Path]:
    """Reward reuse (paper App. H.2): per (task, feedback, teacher), SAC on the ground truth, the
    policy learned jointly with the reward and SAC from scratch on the frozen reward."""
    panels = report.reuse_curves()
    references = _reference_styles(report)
    colours = _colours(report)
    fig, axes = _grid(len(panels), 3)
    for ax, ((task, feedback, teacher), lines) in zip(axes.flat, panels.items(), strict=False):
        _plot_lines(ax, lines, colours, references)
        _panel_axes(ax, task, f"{task}, feedback {format_feedback(feedback)}, {teacher}")
    fig.suptitle("Reward reuse")
    _legend(fig, axes)
    return _save(fig, stem)
