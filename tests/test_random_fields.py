"""Seeded random formations and obstacle fields: ``fvsa_env.Scenario.random``.

Determinism per seed for every formation and field preset, agent counts from 2 to 200, the
documented field parameters (margin to every start and goal position, obstacle counts,
radii, corridor, minimum gaps, the ``gap`` preset's two obstacles), round trips, overrides
and bad input. Parameters are those tabulated in ``src/presets/mod.rs`` / the README.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fvsa_env import Scenario, presets, simulate
from fvsa_env.envs.single import FVSAEnv
from tests.helpers.common import assert_saved_scenario_replays

FORMATIONS = list(presets.FORMATIONS)
SIZED = ["wedge", "line", "grid", "ring", "random"]
FIELDS = list(presets.FIELDS)
DEFAULT_N = {"pentagon": 5, "wedge": 5, "line": 4, "grid": 9, "ring": 8, "random": 6}

#: Documented field parameters: (obstacles, radius range, lateral w, margin, min_gap).
FIELD_PARAMS = {
    "empty": (0, None, None, None, None),
    "sparse": (2, (0.5, 1.5), 2.5, 1.5, 0.5),
    "medium": (4, (0.5, 1.5), 3.0, 1.5, 0.3),
    "dense": (8, (0.4, 1.2), 4.0, 1.5, 0.0),
    "gap": (2, (1.0, 2.0), None, 1.5, None),
}
EPS = 1e-9


def _start_goal_points(s: Scenario) -> np.ndarray:
    return np.vstack([s.start_positions, s.goals])


def _path(s: Scenario):
    """Start centroid, goal centroid, unit direction and length of the start -> goal path."""
    a, b = s.start_positions.mean(axis=0), s.goals.mean(axis=0)
    d = b - a
    length = float(np.linalg.norm(d))
    return a, b, d / length, length


# ---------------------------------------------------------------------------------------
# Determinism
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(("formation", "field"), list(itertools.product(FORMATIONS, FIELDS)))
def test_same_seed_same_scenario_different_seed_different(formation, field):
    for seed in (0, 1, 2**40 + 3):
        a = Scenario.random(seed, formation=formation, field=field)
        b = Scenario.random(seed, formation=formation, field=field)
        assert a == b
        assert a.to_dict() == b.to_dict()
        assert a.n == DEFAULT_N[formation]
        c = Scenario.random(seed + 1, formation=formation, field=field)
        assert c != a
        assert not np.array_equal(c.goals, a.goals)
        if formation == "random":
            assert not np.array_equal(c.shape, a.shape), "random shapes must depend on the seed"


def test_fields_are_pinned_to_their_seed():
    # Pins the portable RNG (PCG64 + libm): the same seed must give this field everywhere.
    d = Scenario.random(3, formation="pentagon", field="sparse").to_dict()
    np.testing.assert_allclose(
        d["goal"]["center"], [-0.2937921997782853, -1.0941386944171025], rtol=1e-12
    )
    np.testing.assert_allclose(
        d["start"]["center"], [8.005369191659721, -14.909642636022475], rtol=1e-12
    )
    got = [[*o["center"], o["radius"]] for o in d["obstacles"]]
    want = [
        [2.456464357631136, -8.316626434368947, 1.3869139292193375],
        [4.731934705992641, -6.0113471292365555, 0.5150591226103356],
    ]
    np.testing.assert_allclose(got, want, rtol=1e-12)


# ---------------------------------------------------------------------------------------
# Formations
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("formation", SIZED)
@pytest.mark.parametrize("n", [2, 3, 4, 9, 17, 50, 200])
def test_sized_presets_take_any_n_from_2_to_200(formation, n):
    s = Scenario.random(5, formation=formation, field="medium", n_agents=n)
    assert s.n == n
    shape = s.shape
    assert shape.shape == (n, 2)
    dist = np.linalg.norm(shape[:, None] - shape[None], axis=-1)
    assert dist[~np.eye(n, dtype=bool)].min() > 0.1, "agents must not coincide"
    co = s.coleaders
    assert len(co) >= 2 and set(co.tolist()) <= set(range(n))
    r = simulate(s, duration=0.2)
    assert r.positions.shape[1:] == (n, 2)
    assert np.all(np.isfinite(r.positions))


def test_pentagon_is_five_agents():
    assert Scenario.random(0, formation="pentagon", n_agents=5).n == 5
    with pytest.raises(ValueError, match="n_agents"):
        Scenario.random(0, formation="pentagon", n_agents=6)


@pytest.mark.parametrize("n", [2, 6, 30, 200])
def test_random_formation_keeps_its_minimum_spacing(n):
    for seed in range(5):
        shape = Scenario.random(seed, formation="random", field="empty", n_agents=n).shape
        dist = np.linalg.norm(shape[:, None] - shape[None], axis=-1)
        assert dist[~np.eye(n, dtype=bool)].min() >= 0.6 - EPS
        assert np.linalg.norm(shape, axis=1).max() <= math.sqrt(n) * 0.75 + EPS


def test_formation_table_and_explicit_shape():
    s = Scenario.random(0, formation={"preset": "grid", "n": 4, "size": 2.0}, field="empty")
    np.testing.assert_allclose(s.shape, [[0, 0], [2, 0], [0, 2], [2, 2]])
    tri = [[0.0, 0.0], [1.5, 0.0], [0.0, 1.5]]
    t = Scenario.random(4, formation=tri, field="sparse")
    np.testing.assert_array_equal(t.shape, tri)


@pytest.mark.parametrize("formation", ["grid", "ring", "random"])
def test_envs_run_with_200_agents(formation):
    env = FVSAEnv(formation=formation, n_agents=200, field="dense")
    obs, _ = env.reset(seed=0)
    assert env.scenario.n == 200 and env.positions.shape == (200, 2)
    assert env.observation_space.contains(obs)
    for _ in range(3):
        obs, r, *_ = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and math.isfinite(r)


# ---------------------------------------------------------------------------------------
# Fields
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("field", FIELDS)
@pytest.mark.parametrize("formation", FORMATIONS)
def test_field_parameters(formation, field):
    count, radius, lateral, margin, min_gap = FIELD_PARAMS[field]
    counts = []
    for seed in range(25):
        s = Scenario.random(seed, formation=formation, field=field)
        obs = s.obstacles
        counts.append(len(obs))
        assert len(obs) <= count
        start, goal, _, length = _path(s)
        assert np.all(np.abs(goal) <= 2.0 + EPS)
        assert 15.0 - EPS <= length <= 25.0 + EPS
        if len(obs) == 0:
            continue
        pts = _start_goal_points(s)
        clear = np.linalg.norm(pts[:, None] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
        assert clear.min() > margin, f"seed {seed}: obstacle within the margin of a start/goal"
        assert np.all(obs[:, 2] >= radius[0] - EPS) and np.all(obs[:, 2] <= radius[1] + EPS)
        if min_gap is not None:
            for i, j in itertools.combinations(range(len(obs)), 2):
                gap = np.linalg.norm(obs[i, :2] - obs[j, :2]) - obs[i, 2] - obs[j, 2]
                assert gap >= min_gap - EPS
        if lateral is not None:
            _, _, d, _ = _path(s)
            rel = obs[:, :2] - start
            along = rel @ d / length
            across = np.abs(rel @ np.array([-d[1], d[0]]))
            assert np.all(along >= 0.2 - 1e-6) and np.all(along <= 0.8 + 1e-6)
            assert np.all(across <= lateral + 1e-6)
    if count:
        assert np.mean(counts) >= 0.5 * count, "fields should mostly get their obstacles"


def _width_across(shape: np.ndarray, d: np.ndarray) -> float:
    proj = shape @ np.array([-d[1], d[0]])
    return float(proj.max() - proj.min())


@pytest.mark.parametrize("formation", FORMATIONS)
def test_gap_field_is_two_obstacles_a_formation_width_apart(formation):
    for seed in range(30):
        s = Scenario.random(seed, formation=formation, field="gap")
        obs = s.obstacles
        assert len(obs) == 2, f"seed {seed}"
        start, _, d, length = _path(s)
        perp = np.array([-d[1], d[0]])
        rel = obs[:, :2] - start
        across = rel @ perp
        along = rel @ d / length
        assert across[0] * across[1] < 0, "one obstacle each side of the path"
        assert np.all(np.abs(along - 0.5) <= 0.1 + 1e-6), "at mid-path"
        assert abs(along[0] - along[1]) < 1e-6, "side by side"
        gap = np.linalg.norm(obs[0, :2] - obs[1, :2]) - obs[0, 2] - obs[1, 2]
        width = _width_across(s.shape, d)
        assert 0.9 * width - 1e-6 <= gap <= 1.3 * width + 1e-6, (seed, gap, width)


def test_field_table_overrides():
    for seed in range(10):
        s = Scenario.random(seed, field={"preset": "sparse", "margin": 3.0, "n_obstacles": 3})
        obs = s.obstacles
        assert len(obs) <= 3
        if len(obs):
            pts = _start_goal_points(s)
            clear = np.linalg.norm(pts[:, None] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
            assert clear.min() > 3.0
    far = Scenario.random(1, field={"preset": "empty", "distance": [40.0, 40.0]})
    assert _path(far)[3] == pytest.approx(40.0)
    assert Scenario.random(1, field={"preset": "dense", "duration": 12.0}).duration == 12.0


# ---------------------------------------------------------------------------------------
# Ordinary scenarios: round trips, overrides
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", [".toml", ".json"])
@pytest.mark.parametrize("formation", FORMATIONS)
def test_round_trip_through_save_and_load(tmp_path, formation, suffix):
    s = Scenario.random(17, formation=formation, field="dense")
    assert_saved_scenario_replays(s, tmp_path / f"s{suffix}", duration=2.0)


def test_round_trip_through_to_dict():
    s = Scenario.random(9, formation="ring", field="gap", n_agents=11)
    assert Scenario.from_dict(s.to_dict()) == s


def test_overrides_apply():
    base = Scenario.random(6, formation="wedge", field="medium")
    over = Scenario.random(6, formation="wedge", field="medium", controller={"nu_gain": 5.0})
    assert over.to_dict()["controller"]["nu_gain"] == 5.0
    assert base.to_dict()["controller"]["nu_gain"] != 5.0
    for key in ("formation", "start", "goal", "obstacles"):
        assert over.to_dict()[key] == base.to_dict()[key], key
    short = Scenario.random(6, formation="wedge", field="medium", sim={"duration": 4.0})
    assert short.duration == 4.0
    r = simulate(short)
    assert r.t[-1] == pytest.approx(4.0) and len(r.t) == round(4.0 / short.dt) + 1
    # The override changes the closed loop.
    a, b = simulate(base, duration=3.0), simulate(over, duration=3.0)
    assert not np.array_equal(a.positions, b.positions)


# ---------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"seed": -1}, "seed"),
        ({"formation": "blob"}, "formation"),
        ({"field": "swamp"}, "field"),
        ({"formation": "grid", "n_agents": 1}, "n_agents"),
        ({"field": {"preset": "sparse", "bogus": 1}}, "field.bogus"),
        ({"field": {"preset": "sparse", "radius": [2.0, 1.0]}}, "field.radius"),
        ({"field": {"preset": "sparse", "margin": -1.0}}, "field.margin"),
        ({"formation": {"preset": "grid", "size": 0.0}}, "formation.size"),
        ({"controller": {"nu_gain": float("nan")}}, "nu_gain"),
    ],
)
def test_bad_input_raises_value_error_naming_it(kw, name):
    kw = {"seed": 0, **kw}
    seed = kw.pop("seed")
    with pytest.raises(ValueError) as ei:
        Scenario.random(seed, **kw)
    assert name in str(ei.value)
