"""Figures: no text overlaps other text or runs off the figure, on every figure the paper's
experiments write (narrow and wide grids, symlog rows) and on `swarm analyze --plot`."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.orchestrator.analysis import plots
from swarm.orchestrator.experiments import paper, results


@pytest.fixture
def checked(monkeypatch):
    """Every figure `plot_grid` builds, with what `overlapping_text` finds on it."""
    found = {}
    build = plots.grid_figure

    def grid_figure(panels, rows, cols, title, notes=None):
        fig = build(panels, rows, cols, title, notes)
        found[title.split(":")[0]] = plots.overlapping_text(fig)
        return fig

    monkeypatch.setattr(plots, "grid_figure", grid_figure)
    return found


@pytest.mark.parametrize("noises", [(0.0,), (0.0, 0.2), paper.NOISES])
def test_the_papers_figures_have_no_overlapping_text(tmp_path, checked, noises):
    plan = paper.Plan(noises=noises, robots=10, runs=1, max_ticks=1000)
    outcomes = paper.simulate_plan(plan)
    written = results.write_figures(outcomes, tmp_path, "10 robots, 2 runs, emulated")
    assert [p.name for p in written] == ["fig4.png", "fig5.png", "fig6.png", "fig7.png"]
    assert sorted(checked) == ["fig4", "fig5", "fig6", "fig7"]
    assert checked == {name: [] for name in checked}


def test_the_analyze_plot_has_no_overlapping_text():
    ticks = np.linspace(1, 0, 80)[:, None, None]
    loads = ticks * np.array([100, 200, 300, 400]) + np.zeros((1, 3, 1))
    title = "automata/random, 30 robots, noise 0.05 (12 logs), a long title to wrap " * 2
    fig = plots.runs_figure(loads, loads / 10, title)
    assert plots.overlapping_text(fig) == []


def test_the_check_sees_overlapping_and_cut_text():
    plt = plots._pyplot()
    fig, ax = plt.subplots(figsize=(3, 2), dpi=100)
    ax.text(0.5, 0.5, "one label", transform=ax.transAxes)
    ax.text(0.52, 0.5, "another label", transform=ax.transAxes)
    fig.suptitle("a title far too long for a figure three inches wide, cut at both sides")
    found = plots.overlapping_text(fig)
    plt.close(fig)
    assert "'one label' overlaps 'another label'" in found
    assert any("runs off the figure" in f for f in found)
