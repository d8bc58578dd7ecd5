"""The replanner: obstacles from the observation only (never from the scenario), the map it
keeps, its plans, and the episodes it plays."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")

from fvsa_env import Scenario  # noqa: E402
from fvsa_env.benchmark import VALIDATION_SEEDS, run_episodes  # noqa: E402
from fvsa_env.controllers import planner as pl  # noqa: E402
from fvsa_env.controllers import replanner as rp  # noqa: E402
from fvsa_env.controllers import resolve  # noqa: E402
from fvsa_env.envs.vector import FVSAVectorEnv  # noqa: E402
from fvsa_env.observation import slots  # noqa: E402


def _env(formation: str, field: str, seed: int, **kw):
    venv = FVSAVectorEnv(num_envs=1, formation=formation, field=field, **pl.ENV_KWARGS, **kw)
    obs, _ = venv.reset(seed=seed)
    return venv, obs


def test_sightings_are_the_observed_obstacles_in_the_planning_frame():
    venv, obs = _env("ring", "dense", 1_000_003)
    scn = venv.scenario(0)
    field = pl.read_field(scn)  # the truth, in the frame of the goal centroid
    c = resolve("replanner", "ring", "dense")
    seen = c.sightings(slots(obs, pl.K_OBSTACLES)[0], field["offsets"])
    assert len(seen) > 0
    # every sighting is an obstacle of the field (to the observation's float32 precision)
    for x, y, r in seen:
        d = np.hypot(field["obstacles"][:, 0] - x, field["obstacles"][:, 1] - y)
        j = int(np.argmin(d))
        assert d[j] < 1e-4 and abs(field["obstacles"][j, 2] - r) < 1e-5, (x, y, r)
    m = rp._Map()
    assert m.add(seen) and not m.add(seen)  # the same sightings again add nothing
    assert len(m.obstacles) <= len(field["obstacles"])
    venv.close()


def _without_obstacles(scn) -> Scenario:
    d = scn.to_dict()
    d["obstacles"] = []
    return Scenario.from_dict(d)


def test_the_replanner_never_reads_the_obstacles_of_the_scenario():
    # the same episode, the controller given the scenario without its obstacles: the same
    # actions at every step, so the obstacles it avoids come from the observation alone
    venv, obs = _env("pentagon", "dense", VALIDATION_SEEDS[0] + 3)
    scn = venv.scenario(0)
    assert len(scn.obstacles) > 0
    a, b = resolve("replanner", "pentagon", "dense"), resolve("replanner", "pentagon", "dense")
    a.reset([0], [scn])
    b.reset([0], [_without_obstacles(scn)])
    for _ in range(200):
        act_a, act_b = a.act(obs), b.act(obs)
        np.testing.assert_array_equal(act_a, act_b)
        obs, _, term, trunc, _ = venv.step(act_a)
        if term[0] or trunc[0]:
            break
    assert a.plans > 1  # it planned again as it saw more of the field
    venv.close()


def test_the_replanner_needs_the_scenarios():
    c = resolve("replanner", "pentagon", "medium")
    assert c.needs_scenarios
    with pytest.raises(ValueError, match="needs the episodes' scenarios"):
        c.reset([0], None)
    _, obs = _env("pentagon", "medium", 1)
    with pytest.raises(ValueError, match="no scenario for environment row 0"):
        c.act(obs)


@pytest.mark.slow
@pytest.mark.parametrize("formation,field", [("pentagon", "dense"), ("ring", "medium")])
def test_the_replanner_reaches_the_goal_without_contact(formation, field):
    c = resolve("replanner", formation, field)
    seeds = range(VALIDATION_SEEDS[0], VALIDATION_SEEDS[0] + 16)
    recs = run_episodes(c, seeds, {"formation": formation, "field": field}, num_envs=16)
    ok = np.array([r["success"] for r in recs])
    assert ok.mean() >= 0.9, ok.mean()
