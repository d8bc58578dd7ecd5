"""The benchmark's figures are readable (legend, start markers, scale bar, equal panels,
one clearance panel per controller, titles naming formation and field), and human
rendering without a display says so instead of silently sleeping."""

from __future__ import annotations

import warnings

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from fvsa_env import benchmark as ev  # noqa: E402
from fvsa_env.envs.single import FVSAEnv  # noqa: E402
from tests.helpers.common import plotted_figures  # noqa: E402


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    report = ev.evaluate(
        ["analytic", "no-avoid", "all-avoid", "analytic-paper"],
        episodes=6,
        field="sparse",
        formation="ring",
        num_envs=6,
        progress=False,
        max_episode_steps=200,
    )
    files, captured = plotted_figures(report, tmp_path_factory.mktemp("plots"))
    assert [f.name for f in files] == ["rates.png", "clearance_hist.png", "fields_grid.png"]
    assert all(f.stat().st_size > 5000 for f in files)
    return captured


def test_fields_grid_has_legend_start_markers_scale_bar_and_equal_panels(figures):
    fig = figures["fields_grid.png"]
    (legend,) = fig.legends
    labels = {t.get_text() for t in legend.get_texts()}
    assert {"co-leader path", "interior robot path", "start", "goal", "obstacle"} <= labels
    assert "ring formation" in fig._suptitle.get_text()
    assert "sparse field" in fig._suptitle.get_text()
    axes = fig.axes
    assert len(axes) == 2 * 4
    spans = {(round(np.diff(a.get_xlim())[0], 9), round(np.diff(a.get_ylim())[0], 9)) for a in axes}
    assert len(spans) == 1, "every panel has the same scale"
    ((w, h),) = spans
    assert w == pytest.approx(h)
    sizes = {tuple(np.round(a.get_position().size, 6)) for a in axes}
    assert len(sizes) == 1, "panels of one size"
    for a in axes:
        assert a.get_aspect() == 1.0
        assert any(t.get_text().endswith(" m") for t in a.texts), "scale bar label"
        # start markers: open circles at the first sample of every robot
        starts = [
            ln for ln in a.lines if ln.get_marker() == "o" and ln.get_markerfacecolor() == "none"
        ]
        assert len(starts) == 1 and len(starts[0].get_xdata()) == 8
        assert "field" in a.get_title()


def test_clearance_distributions_are_one_panel_per_controller(figures):
    fig = figures["clearance_hist.png"]
    assert len(fig.axes) == 4
    title = fig.axes[0].get_title()
    assert "ring formation" in title and "sparse field" in title
    names = ["analytic", "no-avoid", "all-avoid", "analytic-paper"]
    for a, name in zip(fig.axes, names, strict=True):
        assert any(t.get_text().startswith(f"{name}:") for t in a.texts)
    xl = {a.get_xlim() for a in fig.axes}
    assert len(xl) == 1, "shared x axis"


def test_rates_title_names_formation_and_field(figures):
    fig = figures["rates.png"]
    ax = fig.axes[0]
    assert "ring formation" in ax.get_title() and "sparse field" in ax.get_title()
    (legend,) = fig.legends  # the figure's, below the axes: it never covers a bar
    assert len(legend.get_texts()) == 4


def test_human_render_without_a_display_says_so_once_and_does_not_wait(monkeypatch, capsys):
    import matplotlib.pyplot as plt

    def no_pause(*_a, **_k):
        raise AssertionError("human rendering waited on a headless machine")

    monkeypatch.setattr(plt, "pause", no_pause)
    env = FVSAEnv(render_mode="human", field="sparse")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a message, not a warning (env checkers stay quiet)
        env.reset(seed=0)
        for _ in range(5):
            env.step(np.zeros(env.action_space.shape, np.float32))
            assert env.render() is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "no display" in err[0] and "rgb_array" in err[0] and "'agg'" in err[0]
    assert env._window.headless
    env.close()
