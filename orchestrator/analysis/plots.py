"""Figures (matplotlib, Agg backend): load curves l_j(t), the paper's performance index.

Every function takes arrays and a path and writes one PNG; nothing here reads
logs or runs a simulation. Curves are (T, R, K): ticks x runs x tasks. A band is
the mean +- one standard deviation over the runs (floored at 0), drawn when
there are at least two runs.
"""

from __future__ import annotations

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


def plot_runs(loads: np.ndarray, robots: np.ndarray, path: Path, title: str) -> Path:
    """Two panels over the same time axis: load per task, and robots working on each task."""
    plt = _pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 7), sharex=True, constrained_layout=True)
    runs = loads.shape[1]
    spread = "mean ± 1 std" if runs > 1 else "one run"
    draw_curves(top, loads)
    top.set_ylabel(LOAD_LABEL)
    top.set_title(f"{title}\nload per task ({spread} over {runs} run{'s' * (runs > 1)})")
    top.legend(loc="upper right", ncols=min(4, loads.shape[2]))
    draw_curves(bottom, robots, label=False)
    bottom.set_ylabel("robots on the task")
    bottom.set_xlabel(TICK_LABEL)
    bottom.set_title("robots per task")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
    """Small multiples: one panel per (row, column) of mean load curves with spread bands.

    Panels of a row share their axes (so the columns, e.g. noise levels, compare
    at a glance). A row whose slowest run lasts more than 20 times as long as it
    takes to clear half the load (RTM with random selection: a long tail of a few
    units) is drawn on symlog axes, so that both the fast start and the tail show.
    ``notes`` are printed in a panel's corner (e.g. its makespan).
    """
    plt = _pyplot()
    fig, axes = plt.subplots(
        len(rows),
        len(cols),
        figsize=(3.4 * len(cols) + 1.2, 2.7 * len(rows) + 1.1),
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
    fig.suptitle(f"{title}\nmean over {runs} runs, band ± 1 std", fontsize=12)
    fig.supxlabel(TICK_LABEL)
    fig.supylabel(LOAD_LABEL)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside right upper", title="task load")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
