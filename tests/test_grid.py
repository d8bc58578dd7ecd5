"""The preset grid: paired fields, controllers that do not fit a preset skipped, merged runs."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("scipy")

from fvsa_env import _core  # noqa: E402
from fvsa_env.benchmark import grid as pg  # noqa: E402


def test_grid_presets_are_the_engines():
    assert set(pg.FORMATIONS) == set(_core.FORMATION_PRESETS)
    assert set(pg.FIELDS) == set(_core.FIELD_PRESETS) - {"empty"}
    assert len(pg.PRESETS) == len(pg.FORMATIONS) * len(pg.FIELDS)


@pytest.mark.slow
def test_preset_grid_pairs_the_fields_skips_what_does_not_fit_and_merges():
    a = pg.run_grid(["pentagon/medium", "ring/gap"], ["analytic", "ppo-dnu-pentagon"], episodes=4)
    b = pg.run_grid(
        ["pentagon/medium", "ring/gap"], ["planner"], episodes=4, all_avoid_where_interior=False
    )
    ring = a["presets"]["ring/gap"]
    assert (
        "ppo-dnu-pentagon" in ring["skipped"]
        and "trained on formation 'pentagon'" in ring["skipped"]["ppo-dnu-pentagon"]
    )
    assert set(ring["controllers"]) == {"analytic", "all-avoid"}
    m = pg.merge([a, b])
    pent = m["presets"]["pentagon/medium"]
    assert set(pent["controllers"]) == {"analytic", "ppo-dnu-pentagon", "planner"}
    assert {frozenset((t["a"], t["b"])) for t in pent["paired"]} == {
        frozenset(("analytic", "ppo-dnu-pentagon")),
        frozenset(("analytic", "planner")),
    }
    # the merged test is the one a single run of both controllers gives
    both = pg.run_grid(["pentagon/medium"], ["analytic", "planner"], episodes=4)
    want = next(
        t for t in both["presets"]["pentagon/medium"]["paired"] if "planner" in (t["a"], t["b"])
    )
    got = next(t for t in pent["paired"] if "planner" in (t["a"], t["b"]))
    assert got == want
    assert len(pg.format_grid(m).splitlines()) == 2 + 3 + 3  # header, pentagon, ring rows


def _outcome(success: str) -> dict:
    zeros = "0" * len(success)
    return {
        "seeds": [0, len(success) - 1],
        "success": success,
        "obstacle_collision": zeros,
        "interior_collision": zeros,
        "agent_collision": zeros,
    }


def test_every_controller_is_tested_against_each_baseline_with_holm_over_the_presets():
    report = {"presets": {}}
    for preset, (law, re, lr) in {
        "a/x": ("0" * 20, "1" * 20, "1" * 20),  # learned wins 20/0 over the law, ties the replanner
        "b/x": ("0" * 10 + "1" * 10, "1" * 20, "1" * 12 + "0" * 8),  # 10 won, 8 lost
    }.items():
        outcomes = {"analytic": _outcome(law), "replanner": _outcome(re), "learned": _outcome(lr)}
        report["presets"][preset] = {"outcomes": outcomes, "paired": pg._paired(outcomes)}
    pairs = {frozenset((t["a"], t["b"])) for t in report["presets"]["a/x"]["paired"]}
    assert pairs == {
        frozenset(("analytic", "replanner")),
        frozenset(("analytic", "learned")),
        frozenset(("replanner", "learned")),
    }
    law = pg.holm_across_presets(report, "learned", "analytic")
    assert (law["a/x"]["won"], law["a/x"]["lost"]) == (20, 0)
    assert (law["b/x"]["won"], law["b/x"]["lost"]) == (10, 8)
    # Holm over the two presets: the smaller p doubled, the larger kept (and at least it)
    assert law["a/x"]["p_holm"] == pytest.approx(2 * law["a/x"]["p_value"])
    assert law["b/x"]["p_holm"] == pytest.approx(max(law["b/x"]["p_value"], law["a/x"]["p_holm"]))
    rep = pg.holm_across_presets(report, "learned", "replanner")
    assert (rep["b/x"]["won"], rep["b/x"]["lost"]) == (0, 8) and rep["a/x"]["p_value"] == 1.0
    assert pg.paired_test(report["presets"]["a/x"], "learned", "planner") is None
