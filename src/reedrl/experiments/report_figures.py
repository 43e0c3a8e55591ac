"""The report's figures (matplotlib, Agg backend): learning curves, reward stability, reuse.

Each ``plot_*`` function takes a :class:`reedrl.experiments.report.Report` and a path stem and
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

from reedrl.experiments.report import Curve, Report, format_feedback  # noqa: E402

FORMATS = ("png", "pdf")
PANEL_SIZE = (4.0, 3.0)  # inches per panel
REFERENCE_STYLE = {"color": "black", "linestyle": "--"}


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
        fig.savefig(path, bbox_inches="tight", dpi=120)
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


def _plot_lines(ax: plt.Axes, lines: list[tuple[str, Curve]], colours: dict[str, tuple], reference: str) -> None:
    for name, curve in lines:
        style = dict(REFERENCE_STYLE) if name == reference else {"color": colours.get(name)}
        ax.plot(curve.steps, curve.mean, label=name, **style)
        if curve.n > 1:
            ax.fill_between(curve.steps, curve.mean - curve.sd, curve.mean + curve.sd, alpha=0.2, color=style["color"], linewidth=0)


def _panel_axes(ax: plt.Axes, task: str, title: str) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("success rate" if task.startswith("metaworld/") else "eval return")
    ax.grid(alpha=0.3)


def _reference_name(report: Report) -> str:
    references = [r for r in report.runs if r.kind == "reference"]
    return references[0].method if references else "SAC"


def plot_learning_curves(report: Report, stem: Path) -> list[Path]:
    """One panel per (task, feedback): each method's mean and s.d. band over seeds, with SAC on
    the ground truth (dashed) in every panel of its task; MetaWorld panels plot success rate.
    Tasks with only SAC runs get a panel of their own."""
    panels = report.learning_curves()
    reference = _reference_name(report)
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
            _plot_lines(ax, panels[keys[j]], colours, reference)
            _panel_axes(ax, task, task if feedback is None else f"{task}, feedback {format_feedback(feedback)}")
    fig.suptitle(f"Learning curves ({report.teacher} teacher)" if report.teacher else "Learning curves")
    _legend(fig, axes)
    return _save(fig, stem)


def plot_stability(report: Report, stem: Path) -> list[Path]:
    """Reward stability (paper App. H.1): per (task, feedback) panel, bars of each method's mean
    probe variance (s.d. over seeds as error bars), grouped by teacher on the x axis."""
    table = report.stability
    assert table is not None
    panels: dict[tuple, list[tuple]] = {}
    for row in table.rows:
        panels.setdefault(row[:2], []).append(row)
    colours = _colours(report)
    fig, axes = _grid(len(panels), 3)
    width = 0.8 / max(1, len(table.columns))
    for ax, ((task, feedback), rows) in zip(axes.flat, panels.items(), strict=False):
        x = np.arange(len(rows))
        for j, method in enumerate(table.columns):
            cells = [table.cell(row, method) for row in rows]
            means = [c.mean if c is not None else np.nan for c in cells]
            sds = [c.sd if c is not None and not math.isnan(c.sd) else 0.0 for c in cells]
            ax.bar(x + (j - (len(table.columns) - 1) / 2) * width, means, width, yerr=sds, capsize=2,
                   label=method, color=colours[method])
        ax.set_xticks(x, [str(row[2]) for row in rows])
        ax.set_title(f"{task}, feedback {format_feedback(feedback)}", fontsize=9)
        ax.set_xlabel("teacher")
        ax.set_ylabel("reward variance across updates")
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle("Reward stability (lower is more stable)")
    _legend(fig, axes)
    return _save(fig, stem)


def plot_reuse(report: Report, stem: Path) -> list[Path]:
    """Reward reuse (paper App. H.2): per (task, feedback, teacher), SAC on the ground truth, the
    policy learned jointly with the reward and SAC from scratch on the frozen reward."""
    panels = report.reuse_curves()
    reference = _reference_name(report)
    colours = _colours(report)
    fig, axes = _grid(len(panels), 3)
    for ax, ((task, feedback, teacher), lines) in zip(axes.flat, panels.items(), strict=False):
        _plot_lines(ax, lines, colours, reference)
        _panel_axes(ax, task, f"{task}, feedback {format_feedback(feedback)}, {teacher}")
    fig.suptitle("Reward reuse")
    _legend(fig, axes)
    return _save(fig, stem)
