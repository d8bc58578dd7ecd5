"""fvsa_env.plotting and examples/reproduce_paper.py."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from fvsa_env import Scenario, simulate  # noqa: E402
from fvsa_env.plotting import plot_rollout, snapshot_indices  # noqa: E402
from tests.helpers.common import SCENARIOS  # noqa: E402


def test_plot_rollout_three_panels(tmp_path):
    r = simulate(Scenario.load(SCENARIOS / "fig4_two_distant_obstacles.toml"), duration=5.0)
    fig = plot_rollout(r, tmp_path / "deep" / "fig.png", title="test")
    assert len(fig.axes) == 3
    plane = fig.axes[0]
    assert len(plane.patches) == 2  # the two obstacles
    assert (tmp_path / "deep" / "fig.png").read_bytes()[:4] == b"\x89PNG"
    # without a path: nothing written, a figure returned
    assert plot_rollout(r).axes


def test_snapshot_indices():
    t = np.arange(11.0)
    pos = np.zeros((11, 2, 2))
    pos[:, :, 0] = np.arange(11.0)[:, None] ** 2  # fast at the end
    idx = snapshot_indices(t, pos, 4)
    assert idx[0] == 0 and idx[-1] == 10 and len(idx) == 4
    assert snapshot_indices(t, np.zeros((11, 2, 2)), 5) == [0, 10]
    assert snapshot_indices(t, pos, 0) == []


def test_reproduce_paper_runs(tmp_path, capsys, import_script):
    mod = import_script("examples/reproduce_paper.py")
    assert mod.main(["--out", str(tmp_path), "--no-plots"]) == 0
    out = capsys.readouterr().out
    for stem in (
        "fig2_recovery",
        "fig3_one_obstacle",
        "fig4_two_distant_obstacles_g1",
        "fig5_two_close_obstacles",
    ):
        assert stem in out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    # the tuned gains clear every obstacle; the paper's g = 1 does not on Fig. 3
    for stem in ("fig3_one_obstacle", "fig4_two_distant_obstacles", "fig5_two_close_obstacles"):
        assert metrics[stem]["min_clearance_coleaders"] > 0
    assert metrics["fig3_one_obstacle_g1"]["min_clearance_coleaders"] < 0
    assert metrics["fig2_recovery"]["min_obstacle_clearance"] is None
