"""The privileged planner: the field it reads from the scenario, its path, its cost-to-go,
and the episodes it plays."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")

from fvsa_env.benchmark import VALIDATION_SEEDS, run_episodes  # noqa: E402
from fvsa_env.controllers import planner as pl  # noqa: E402
from fvsa_env.controllers import resolve  # noqa: E402
from fvsa_env.envs.vector import FVSAVectorEnv  # noqa: E402
from fvsa_env.observation import per_slot  # noqa: E402


def _scenario(formation: str, field: str, seed: int):
    venv = FVSAVectorEnv(num_envs=1, formation=formation, field=field, **pl.ENV_KWARGS)
    obs, _ = venv.reset(seed=seed)
    return venv.scenario(0), obs


def test_planner_reads_the_field_from_the_scenario_and_its_path_clears_every_obstacle():
    scn, obs = _scenario("ring", "dense", 1_000_003)
    f = pl.read_field(scn)
    goals = np.asarray(scn.goals)
    centre = goals[scn.coleaders].mean(0)
    np.testing.assert_array_equal(f["offsets"], goals[scn.coleaders] - centre)
    obstacles = np.asarray(scn.obstacles)
    np.testing.assert_array_equal(f["obstacles"][:, :2], obstacles[:, :2] - centre)
    np.testing.assert_array_equal(f["obstacles"][:, 2], obstacles[:, 2])
    # the shift the planner starts from: the scenario's, and the observation's to f32
    shift = pl.start_shift(scn)
    slots = obs.reshape(-1, per_slot(pl.K_OBSTACLES))
    np.testing.assert_allclose(pl.formation_shift(pl.active_slots(slots)), shift, atol=1e-5)
    path = pl.plan({**f, "shift": shift})
    np.testing.assert_allclose(path[0], shift)
    np.testing.assert_allclose(path[-1], 0.0)
    # every robot of the desired shape, moved along the path, keeps off every obstacle
    t = np.linspace(0, 1, 50)[:, None]
    along = np.vstack([a + t * (b - a) for a, b in zip(path[:-1], path[1:], strict=True)])
    for ox, oy, r in obstacles:
        for p in goals - centre:
            gap = np.hypot(*(along + p + centre - [ox, oy]).T) - r
            assert gap.min() > 0, (ox, oy, r)


def test_planner_needs_the_scenarios():
    c = resolve("planner", "pentagon", "medium")
    assert c.needs_scenarios
    with pytest.raises(ValueError, match="needs the episodes' scenarios"):
        c.reset([0], None)
    _, obs = _scenario("pentagon", "medium", 1)
    with pytest.raises(ValueError, match="no scenario for environment row 0"):
        c.act(obs)


def test_cost_to_go_leads_every_cell_to_the_goal_in_sight():
    scn, _ = _scenario("grid", "dense", 1_000_004)
    field = {**pl.read_field(scn), "shift": pl.start_shift(scn)}
    ctg = pl.CostToGo(field)
    g = ctg.grid
    rng = np.random.default_rng(3)
    free = np.flatnonzero(~g.blocked)
    for v in rng.choice(free, 50, replace=False):
        x = g.cells[v] + rng.uniform(-0.05, 0.05, 2)
        p = ctg.lookahead(x, 1.6)
        assert np.hypot(*(p - x)) <= 1.6 + 1e-9
        assert np.all(p == 0) or g.visible(x, p)
        # following the lookahead from a free cell reaches the goal without a blocked cell
        for _ in range(400):
            if np.hypot(*x) < 1e-9:
                break
            x = ctg.lookahead(x, 1.6)
            assert not g.blocked[g.node(x)]
        assert np.hypot(*x) < 1e-9
    path = pl.plan(field)
    assert np.allclose(path[0], field["shift"]) and np.allclose(path[-1], 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("formation,field", [("pentagon", "dense"), ("grid", "gap")])
def test_planner_reaches_the_goal_without_contact(formation, field):
    c = resolve("planner", formation, field)
    seeds = range(VALIDATION_SEEDS[0], VALIDATION_SEEDS[0] + 24)
    recs = run_episodes(c, seeds, {"formation": formation, "field": field}, num_envs=24)
    ok = np.array([r["success"] for r in recs])
    assert ok.mean() >= 0.9, ok.mean()


def test_the_waypoint_residual_divides_by_each_co_leaders_mass():
    """The attract law is a force and the planner's residual an acceleration: the residual
    is divided by each co-leader's mass (the episode's drawn masses), so that the law is
    attracted to the waypoint itself. With unit masses it is the undivided one, bit for bit;
    under randomized masses the planner reaches every goal (with the undivided residual it
    fell short on a third of these fields)."""
    kw = {"formation": "pentagon", "field": "medium", "randomize_mass": 1.25}
    venv = FVSAVectorEnv(num_envs=1, **kw, **pl.ENV_KWARGS)
    venv.reset(seed=VALIDATION_SEEDS[0])
    s = venv.scenario(0)
    m = np.asarray(s.to_dict()["formation"]["mass"], dtype=float)
    assert np.array_equal(pl.slot_inverse_masses(s), 1.0 / m[np.asarray(s.coleaders)])
    active = np.ones((1, 5), dtype=bool)
    accel = np.array([[30.0, -20.0]])
    unit = pl.slot_residuals(accel, active).reshape(5, 2)
    assert np.array_equal(unit, pl.slot_residuals(accel, active, np.ones((1, 5))).reshape(5, 2))
    scaled = pl.slot_residuals(accel, active, pl.slot_inverse_masses(s)[None]).reshape(5, 2)
    assert np.allclose(scaled, unit / m[np.asarray(s.coleaders)][:, None], rtol=1e-6)
    c = resolve("planner", "pentagon", "medium")
    seeds = range(VALIDATION_SEEDS[0], VALIDATION_SEEDS[0] + 12)
    recs = run_episodes(c, seeds, {"formation": "pentagon", "field": "medium",
                                   "randomize_mass": 1.25}, num_envs=12)  # fmt: skip
    assert all(r["reached"] for r in recs), [r["final_goal_error"] for r in recs]
