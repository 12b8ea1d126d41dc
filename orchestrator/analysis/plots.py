"""Figures (matplotlib, Agg backend): load curves l_j(t), the paper's performance index.

Every function takes arrays and a path and writes one PNG; nothing here reads
logs or runs a simulation. Curves are (T, R, K): ticks x runs x tasks. A band is
the mean +- one standard deviation over the runs (floored at 0), drawn when
there are at least two runs.
"""

from __future__ import annotations

import itertools
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

TASK_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
LOAD_LABEL = "pending load $l_j(t)$ (load units)"
TICK_LABEL = "time (ticks)"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colour(task: int) -> str:
    return TASK_COLOURS[task % len(TASK_COLOURS)]


def draw_curves(ax, curves: np.ndarray, *, band: bool = True, label: bool = True) -> None:
    """Mean over runs of each task's curve, with a +-1 std band; ``curves`` is (T, R, K)."""
    ticks = np.arange(curves.shape[0])
    mean = curves.mean(axis=1)
    std = curves.std(axis=1, ddof=1) if curves.shape[1] > 1 else None
    for j in range(curves.shape[2]):
        ax.plot(ticks, mean[:, j], color=_colour(j), lw=1.6, label=f"task {j}" if label else None)
        if band and std is not None:
            lo = np.maximum(0.0, mean[:, j] - std[:, j])
            ax.fill_between(ticks, lo, mean[:, j] + std[:, j], color=_colour(j), alpha=0.2, lw=0)
    ax.set_xlim(0, max(1, curves.shape[0] - 1))
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)


def _wrap(text: str, width_in: float, fontsize: float) -> str:
    """``text`` broken at spaces into lines that fit ``width_in`` inches at ``fontsize`` points
    (DejaVu Sans averages about 0.6 em a character)."""
    chars = max(20, int(width_in * 72 / (0.62 * fontsize)))
    return "\n".join(textwrap.fill(line, chars) for line in text.split("\n"))


def _save(fig, path: Path) -> Path:
    fig.savefig(path)  # at the figure's own dpi, the one its text was laid out and checked at
    _pyplot().close(fig)
    return path


def runs_figure(loads: np.ndarray, robots: np.ndarray, title: str):
    """The figure of `plot_runs`, not yet saved."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(9, 7), dpi=110, sharex=True, constrained_layout=True
    )
    runs = loads.shape[1]
    spread = "mean ± 1 std" if runs > 1 else "one run"
    draw_curves(top, loads)
    top.set_ylabel(LOAD_LABEL)
    head = f"{title}\nload per task ({spread} over {runs} run{'s' * (runs > 1)})"
    top.set_title(_wrap(head, 8.0, 12))
    draw_curves(bottom, robots, label=False)
    bottom.set_ylabel("robots on the task")
    bottom.set_xlabel(TICK_LABEL)
    bottom.set_title("robots per task")
    # below the panels, not over the curves or the titles
    fig.legend(loc="outside lower center", ncols=min(7, loads.shape[2]), title="task")
    return fig


def plot_runs(loads: np.ndarray, robots: np.ndarray, path: Path, title: str) -> Path:
    """Two panels over the same time axis: load per task, and robots working on each task."""
    return _save(runs_figure(loads, robots, title), path)


def _long_tail(panels: Sequence[np.ndarray]) -> bool:
    """Whether the slowest run lasts far longer than the typical time to clear half the load."""
    half = []
    for curves in panels:
        total = curves.sum(axis=2)  # (T, R)
        below = total <= total[0] / 2
        half += list(np.where(below.any(axis=0), below.argmax(axis=0), len(total)))
    longest = max(len(c) for c in panels)
    return bool(half) and longest > 20 * max(1.0, float(np.median(half)))


def plot_grid(
    panels: Mapping[tuple[str, str], np.ndarray],
    rows: Sequence[str],
    cols: Sequence[str],
    path: Path,
    title: str,
    notes: Mapping[tuple[str, str], str] | None = None,
) -> Path:
    """Small multiples of mean load curves, one panel per (row, column): see `grid_figure`."""
    return _save(grid_figure(panels, rows, cols, title, notes), path)


def grid_figure(
    panels: Mapping[tuple[str, str], np.ndarray],
    rows: Sequence[str],
    cols: Sequence[str],
    title: str,
    notes: Mapping[tuple[str, str], str] | None = None,
):
    """Small multiples: one panel per (row, column) of mean load curves with spread bands.

    Panels of a row share their axes (so the columns, e.g. noise levels, compare
    at a glance). A row whose slowest run lasts more than 20 times as long as it
    takes to clear half the load (RTM with random selection: a long tail of a few
    units) is drawn on symlog axes, so that both the fast start and the tail show.
    ``notes`` are printed in a panel's corner (e.g. its makespan).
    """
    plt = _pyplot()
    width_in = 3.4 * len(cols) + 1.2
    fig, axes = plt.subplots(
        len(rows),
        len(cols),
        figsize=(width_in, 2.7 * len(rows) + 1.6),
        dpi=100,
        sharey="row",
        squeeze=False,
        constrained_layout=True,
    )
    for i, row in enumerate(rows):
        mine = [panels[(row, c)] for c in cols if (row, c) in panels]
        length = max((c.shape[0] for c in mine), default=1)
        tail = _long_tail(mine)
        for j, col in enumerate(cols):
            ax = axes[i, j]
            curves = panels.get((row, col))
            if curves is not None:
                draw_curves(ax, curves, label=(i, j) == (0, 0))
            ax.set_xlim(0, max(1, length - 1))
            if tail:
                ax.set_xscale("symlog", linthresh=10, linscale=0.6)
                ax.set_yscale("symlog", linthresh=1, linscale=0.6)
            ax.set_ylim(bottom=0)
            if i == 0:
                ax.set_title(col, fontsize=11)
            if i == len(rows) - 1:
                ax.set_xlabel(TICK_LABEL)
            if j == 0:
                label = row + ("\n(symlog axes)" if tail else "")
                ax.set_ylabel(label, fontsize=11, fontweight="bold")
            if notes and (row, col) in notes:
                box = {"boxstyle": "round", "fc": "white", "alpha": 0.8}
                ax.text(
                    0.97,
                    0.95,
                    notes[(row, col)],
                    transform=ax.transAxes,
                    ha="right",
                    va="top",
                    fontsize=8,
                    bbox=box,
                )
    runs = next(iter(panels.values())).shape[1] if panels else 0
    # the title wrapped to the figure's width, the legend in a row below everything: a
    # legend in the right margin ran over a title wider than the panels (fig6 of one noise)
    head = f"{title}\nmean over {runs} runs, band ± 1 std"
    fig.suptitle(_wrap(head, width_in - 0.4, 12), fontsize=12)
    fig.supylabel(
        LOAD_LABEL
    )  # the x label is on each bottom panel: a supxlabel ran under the legend
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        ncols = min(len(handles), max(2, len(cols) * 2))
        fig.legend(handles, labels, loc="outside lower center", ncols=ncols, title="task load")
    return fig


def text_boxes(fig) -> list[tuple[str, object]]:
    """Every piece of text drawn on ``fig`` (titles, labels, tick labels, notes; a legend as
    one box), as (text, window extent), after a draw."""
    renderer = fig.canvas.get_renderer()
    fig.draw_without_rendering()
    texts = list(fig.texts)
    texts += [t for t in (fig._suptitle, fig._supxlabel, fig._supylabel) if t not in texts]
    texts = [t for t in texts if t is not None and t.get_text()]
    boxes = [(t.get_text(), t.get_window_extent(renderer)) for t in texts if t.get_visible()]
    boxes += [("legend", legend.get_window_extent(renderer)) for legend in fig.legends]
    for ax in fig.axes:
        items = [ax.title, ax._left_title, ax._right_title, ax.xaxis.label, ax.yaxis.label]
        items += ax.texts + ax.get_xticklabels() + ax.get_yticklabels()
        boxes += [
            ("legend", legend.get_window_extent(renderer)) for legend in [ax.get_legend()] if legend
        ]
        boxes += [
            (t.get_text(), t.get_window_extent(renderer))
            for t in items
            if t.get_visible() and t.get_text() and _inside_view(ax, t)
        ]
    return boxes


def _inside_view(ax, text) -> bool:
    # matplotlib keeps tick labels for ticks outside the view limits and does not draw them
    if text in ax.get_xticklabels():
        lo, hi = sorted(ax.get_xlim())
        return lo <= text.get_position()[0] <= hi
    if text in ax.get_yticklabels():
        lo, hi = sorted(ax.get_ylim())
        return lo <= text.get_position()[1] <= hi
    return True


def overlapping_text(fig) -> list[str]:
    """What is wrong with the text of ``fig``: pairs of texts that overlap, texts cut by its edge."""
    boxes = text_boxes(fig)
    width, height = fig.canvas.get_width_height()
    found = [
        f"{a!r} overlaps {b!r}"
        for (a, box_a), (b, box_b) in itertools.combinations(boxes, 2)
        if box_a.overlaps(box_b)
    ]
    found += [
        f"{text!r} runs off the figure"
        for text, box in boxes
        if box.x0 < -0.5 or box.y0 < -0.5 or box.x1 > width + 0.5 or box.y1 > height + 0.5
    ]
    return found
