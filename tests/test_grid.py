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
