"""Every figure fits its canvas for 1, 2 and 4 controllers: no title, legend, label or
panel is cut off (matplotlib's tight bounding box of the drawn figure lies within the
figure), and rates.png draws every rate of the terminal table, zero-height bars too."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("scipy")

from fvsa_env import benchmark as ev  # noqa: E402
from fvsa_env.benchmark import plots  # noqa: E402
from tests.helpers.common import plotted_figures  # noqa: E402

CONTROLLERS = ["analytic", "no-avoid", "all-avoid", "analytic-paper"]


@pytest.fixture(scope="module")
def report():
    return ev.evaluate(
        CONTROLLERS,
        episodes=3,
        field="sparse",
        formation="grid",
        num_envs=3,
        progress=False,
        max_episode_steps=120,
    )


def _subset(report: dict, names: list[str]) -> dict:
    """The report of the controllers ``names`` alone."""
    return {
        **report,
        "config": {**report["config"], "controllers": names},
        "controllers": {n: report["controllers"][n] for n in names},
        "paired": [p for p in report["paired"] if p["a"] in names and p["b"] in names],
        "episodes": [e for e in report["episodes"] if e["controller"] in names],
    }


def _figures(report: dict, out: Path) -> dict:
    return plotted_figures(report, out)[1]


def _tight(fig):
    """The tight bounding box (inches) of ``fig`` as drawn (make_plots closed it: a new
    Agg canvas draws it again, with its layout)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return fig.get_tightbbox(canvas.get_renderer())


def _assert_inside(fig, name: str) -> None:
    tight = _tight(fig)
    w, h = fig.get_size_inches()
    tol = 0.01
    assert tight.x0 >= -tol and tight.y0 >= -tol, (name, tight, (w, h))
    assert tight.x1 <= w + tol and tight.y1 <= h + tol, (name, tight, (w, h))
    # and at README size: no narrower than about 6 inches (the single-controller grid
    # once was 3 inches, its title and legend cut)
    assert w >= 6.0, (name, w)


@pytest.mark.parametrize("k", [1, 2, 4])
def test_every_figure_fits_its_canvas(report, tmp_path, k):
    figs = _figures(_subset(report, CONTROLLERS[:k]), tmp_path)
    assert sorted(figs) == sorted(plots.PLOT_FILES)
    for name, fig in figs.items():
        _assert_inside(fig, name)
        if fig.legends:
            labels = {t.get_text() for t in fig.legends[0].get_texts()}
            if name == "rates.png":
                assert labels == set(CONTROLLERS[:k])
            else:
                assert {"start", "end", "goal", "obstacle"} <= labels


def test_rates_show_every_rate_of_the_table_and_zero_bars(report, tmp_path):
    fig = _figures(report, tmp_path)["rates.png"]
    ax = fig.axes[0]
    ticks = [t.get_text() for t in ax.get_xticklabels()]
    assert ticks == ["success", "obstacle contact", "interior contact", "agent contact"]
    table = ev.format_report(report)
    for label in ("success", "obstacle contact", "interior contact", "agent contact"):
        assert label in table
    assert "%" in ax.get_ylabel()
    # each bar is labelled with its value; a bar of height 0 gets a line at 0
    values = [t.get_text() for t in ax.texts]
    assert len(values) == len(CONTROLLERS) * 4
    zeros = [
        report["controllers"][n][f"{k}_rate"] == 0
        for n in CONTROLLERS
        for k, _ in plots.RATE_PANELS
    ]
    flat = [ln for ln in ax.lines if np.allclose(ln.get_ydata(), 0) and ln.get_linewidth() >= 3]
    assert len(flat) == sum(zeros)


def test_the_end_marker_is_drawn_over_the_goal(report, tmp_path):
    fig = _figures(_subset(report, CONTROLLERS[:1]), tmp_path)["fields_grid.png"]
    for ax in fig.axes:
        goal = next(ln for ln in ax.lines if ln.get_marker() == "+")
        end = next(
            ln for ln in ax.lines if ln.get_marker() == "o" and ln.get_markerfacecolor() != "none"
        )
        assert end.get_zorder() > goal.get_zorder()
        assert goal.get_markersize() > end.get_markersize()


def test_rollout_figure_fits_its_canvas(tmp_path):
    from fvsa_env import Scenario, simulate
    from fvsa_env.plotting import plot_rollout

    fig = plot_rollout(simulate(Scenario.load("fig3"), duration=5.0), tmp_path / "r.png")
    tight = _tight(fig)
    w, h = fig.get_size_inches()
    assert tight.x0 >= -0.01 and tight.y0 >= -0.01
    assert tight.x1 <= w + 0.01 and tight.y1 <= h + 0.01
