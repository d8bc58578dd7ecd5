"""Stated bounds: every value beyond its bound, every huge count and every malformed nesting
is a ValueError (or MemoryError) naming the key or argument; never a panic, an abort, a
RecursionError or a silent NaN."""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np
import pytest

import fvsa_env  # noqa: F401 - registers FVSA-v0
from fvsa_env import Scenario, _core, simulate
from fvsa_env.envs.vector import FVSAVectorEnv
from fvsa_env.sb3 import SB3VecEnv

BASE = {"formation": {"shape": [[0, 0], [1, 0.6], [2, -0.3]]}}


def _with(section: str, key: str, value):
    d = {k: dict(v) for k, v in BASE.items()}
    d.setdefault(section, {})[key] = value
    return d


@pytest.mark.parametrize(
    "section, key, value, named",
    [
        ("formation", "mass", 2e-308, "formation.mass"),
        ("formation", "mass", 1e300, "formation.mass"),
        ("formation", "mass", [1, 1, 1e-300], "formation.mass[2]"),
        ("formation", "stiffness", 1e300, "formation.stiffness"),
        ("formation", "damping", {"x": [1, 1e300], "y": [1, 1]}, "formation.damping.x[1]"),
        ("formation", "shape", [[0, 0], [1, 0.6], [1e13, 0]], "formation.shape[2][0]"),
        ("formation", "shape", [[0, 0], [1e154, 1e154]], "formation.shape[1][0]"),
        ("start", "center", [1e200, 0], "start.center[0]"),
        ("start", "positions", [[0, 0], [1, 0], [0, 2e6]], "start.positions[2][1]"),
        ("start", "velocities", [[0, 0], [0, 0], [1e5, 0]], "start.velocities[2][0]"),
        ("goal", "center", [0, -1e7], "goal.center[1]"),
        ("controller", "alpha", 1e300, "controller.alpha"),
        ("controller", "nu_gain", 1e300, "controller.nu_gain"),
        ("controller", "nu_d_min", 1e300, "controller.nu_d_min"),
        ("sim", "duration", 1e9, "sim.duration"),
        ("sim", "dt", 100.0, "sim.dt"),
        ("sim", "contact_distance", 1e300, "sim.contact_distance"),
        ("", "name", "x" * 2000, "name"),
    ],
)
def test_scenario_bounds_name_the_key(section, key, value, named):
    d = _with(section, key, value) if section else {**BASE, key: value}
    with pytest.raises(ValueError) as e:
        Scenario.from_dict(d)
    assert str(e.value).startswith(named + ":"), str(e.value)


@pytest.mark.parametrize(
    "extra",
    [
        {"formation": {"shape": [[-1e6, 0], [1e6, 0], [0, 1e6]]}},
        {"formation": {"shape": [[0, 0], [1, 0], [0, 1]], "mass": 1e-6}},
        {"formation": {"shape": [[0, 0], [1, 0], [0, 1]], "mass": 1e6, "stiffness": 1e9}},
        {
            "formation": {"shape": [[0, 0], [1, 0], [0, 1]]},
            "start": {"velocities": [[1e4, 0], [0, -1e4], [0, 0]]},
        },
    ],
)
def test_values_at_the_bounds_are_accepted_and_finite(extra):
    r = simulate(Scenario.from_dict({**extra, "sim": {"duration": 0.1, "dt": 0.05}}))
    assert np.isfinite(r.positions).all() and np.isfinite(r.velocities).all()
    assert np.isfinite(r.metrics["final_goal_error"])


def test_every_bound_at_once_is_finite_or_a_clean_error():
    # the lightest masses, the widest formation and the fastest start together: the
    # integrator may find the tolerances unreachable, and then says so naming the key
    d = {
        "formation": {"shape": [[-1e6, 0], [1e6, 0], [0, 1e6]], "mass": 1e-6},
        "start": {"velocities": [[1e4, 0], [0, -1e4], [0, 0]]},
        "sim": {"duration": 0.1, "dt": 0.05},
    }
    try:
        r = simulate(Scenario.from_dict(d))
    except ValueError as e:
        assert str(e).startswith("sim."), str(e)
    else:
        assert np.isfinite(r.positions).all()


def test_obstacle_counts_are_bounded():
    obs = [{"center": [100.0 + 3 * k, 50.0], "radius": 1.0} for k in range(10_001)]
    with pytest.raises(ValueError, match="^obstacles:"):
        Scenario.from_dict({**BASE, "obstacles": obs})
    with pytest.raises(ValueError, match="^obstacles\\[0\\].radius:"):
        Scenario.from_dict({**BASE, "obstacles": [{"center": [50, 50], "radius": 1e300}]})


@pytest.mark.parametrize(
    "duration, dt, match",
    [
        (1e9, None, "^duration:"),
        (None, 1e-12, "^dt: .* steps"),
        (1e300, 1e-300, "^duration:"),
        (1e6, 1e-3, "^dt: .* steps"),
        (None, 5.0, "^dt:"),
    ],
)
def test_simulate_checks_steps_before_allocating(duration, dt, match):
    s = Scenario.from_dict(BASE)
    with pytest.raises(ValueError, match=match):
        simulate(s, duration=duration, dt=dt)


def test_simulate_memory_is_checked_before_allocating():
    # 1e8 steps of 1e5 agents: in bounds, far more memory than any machine has
    s = Scenario.from_dict(
        {
            "formation": {"shape": [[i, (i * 7) % 13] for i in range(100_000)]},
            "sim": {"duration": 1e6, "dt": 0.01},
        }
    )
    with pytest.raises(MemoryError, match="simulate"):
        simulate(s)


def test_batch_size_is_bounded_and_memory_checked():
    with pytest.raises(ValueError, match="^num_envs:"):
        gym.make_vec("FVSA-v0", num_envs=10**8)
    with pytest.raises((ValueError, MemoryError), match="num_envs"):
        FVSAVectorEnv(num_envs=1_000_000, formation="grid", n_agents=100_000, field="empty")


@pytest.mark.parametrize(
    "call, named",
    [
        (lambda: Scenario.random(2**64), "seed"),
        (lambda: Scenario.random(-1), "seed"),
        (lambda: Scenario.random(0, formation="grid", n_agents=-1), "n_agents"),
        (lambda: Scenario.random(0, formation="grid", n_agents=2**70), "n_agents"),
        (lambda: _core.random_scenario(2**64, "pentagon", "sparse"), "seed"),
        (lambda: FVSAVectorEnv(num_envs=2, threads=-1), "threads"),
        (lambda: FVSAVectorEnv(num_envs=2, max_episode_steps=-1), "max_episode_steps"),
        (lambda: SB3VecEnv(num_envs=2, seed=-1), "seed"),
        (lambda: SB3VecEnv(num_envs=2).seed(2**64), "seed"),
        (lambda: gym.make("FVSA-v0").reset(seed=-1), "seed"),
        (lambda: gym.make("FVSA-v0", n_agents=-1, formation="grid"), "n_agents"),
        (lambda: gym.make("FVSA-v0", k_obstacles=-1), "k_obstacles"),
    ],
)
def test_integer_arguments_are_checked(call, named):
    with pytest.raises(ValueError) as e:
        call()
    assert str(e.value).startswith(named), str(e.value)


@pytest.mark.parametrize(
    "kwargs, named",
    [
        ({"field": {"heading": [-1e308, 1e308]}}, "field.heading[0]"),
        ({"field": {"preset": "medium", "lateral": 1e308}}, "field.lateral"),
        ({"field": {"preset": "gap", "gap_factor": [-1e308, 1e308]}}, "field.gap_factor[0]"),
        ({"field": {"preset": "medium", "radius": [1, 1e300]}}, "field.radius[1]"),
        ({"field": {"preset": "medium", "distance": [1, 1e300]}}, "field.distance[1]"),
        ({"field": {"preset": "medium", "margin": 1e300}}, "field.margin"),
        ({"field": {"preset": "medium", "n_obstacles": 10**6}}, "field.n_obstacles"),
        ({"field": {"preset": "medium", "duration": 1e300}}, "field.duration"),
        ({"formation": {"preset": "random", "size": 1e308}}, "formation_size"),
        ({"formation": {"preset": "ring", "n": 100_000, "size": 1e3}}, "formation_size"),
        ({"formation": {"preset": "random", "n": 50_000}}, "n_agents"),
        ({"formation": [[0, 0], [1, float("inf")]]}, "formation[1][1]"),
    ],
)
def test_field_and_formation_parameters_never_panic(kwargs, named):
    with pytest.raises(ValueError) as e:
        Scenario.random(0, **kwargs)
    assert str(e.value).startswith(named), str(e.value)


@pytest.mark.parametrize(
    "kwargs, named",
    [
        ({"formation": "random", "formation_size": 1e308}, "formation_size"),
        ({"formation_size": 1e200}, "formation_size"),
        ({"action_mode": "accel", "residual_scale": 1e308}, "residual_scale"),
        ({"dt": 100.0}, "dt"),
        ({"goal_tolerance": 1e300}, "goal_tolerance"),
        ({"reward_weights": {"success": 1e300}}, "reward_weights.success"),
    ],
)
def test_env_parameters_are_bounded(kwargs, named):
    with pytest.raises(ValueError) as e:
        gym.make("FVSA-v0", **kwargs)
    assert str(e.value).startswith(named), str(e.value)


def test_largest_residual_keeps_rewards_finite():
    env = gym.make("FVSA-v0", action_mode="accel", residual_scale=1e6, field="empty")
    env.reset(seed=0)
    for _ in range(5):
        try:
            obs, r, *_ = env.step(np.ones(env.action_space.shape, np.float32))
        except ValueError as e:  # the engine may refuse a step it cannot integrate
            assert "step" in str(e) or "finite" in str(e)
            break
        assert np.isfinite(obs).all() and np.isfinite(r)


# ------------------------------------------------------------------------------ nesting


def _deep(n: int):
    x: list = [0.0, 0.0]
    for _ in range(n):
        x = [x]
    return x


@pytest.mark.parametrize("depth", [40, 500, 100_000])
def test_deep_nesting_is_a_value_error(depth, monkeypatch):
    monkeypatch.setattr(sys, "getrecursionlimit", sys.getrecursionlimit)
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 10**6))
    try:
        deep = {"formation": {"shape": _deep(depth)}}
        with pytest.raises(ValueError, match="nested deeper than"):
            Scenario.from_dict(deep)
        with pytest.raises(ValueError, match="nested deeper than"):
            _core.CoreScenario.from_dict(deep)
        with pytest.raises(ValueError, match="nested deeper than"):
            gym.make("FVSA-v0", field={"preset": _deep(depth)})
    finally:
        sys.setrecursionlimit(old)


def test_self_referencing_containers():
    d: dict = {"formation": {}}
    d["formation"]["shape"] = d
    with pytest.raises(ValueError, match="holds itself"):
        Scenario.from_dict(d)
    with pytest.raises(ValueError, match="holds itself"):
        _core.CoreScenario.from_dict(d)
    lst: list = [[0, 0]]
    lst.append(lst)
    with pytest.raises(ValueError, match="holds itself"):
        Scenario.from_dict({"formation": {"shape": lst}})


@pytest.mark.parametrize("fmt", ["json", "toml"])
def test_deep_text_is_a_parse_or_value_error(fmt):
    depth = 5000
    if fmt == "json":
        text = '{"formation": {"shape": ' + "[" * depth + "]" * depth + "}}"
    else:
        text = "[formation]\nshape = " + "[" * depth + "]" * depth + "\n"
    with pytest.raises(ValueError):
        Scenario.from_text(text, fmt)


# ------------------------------------------------------------------------------ duplicates


def test_duplicate_check_reports_the_right_pair():
    with pytest.raises(ValueError, match="agents 1 and 3 share the desired point"):
        Scenario.from_dict({"formation": {"shape": [[0, 0], [1, 0.6], [2, 2], [1, 0.6]]}})
    with pytest.raises(ValueError, match="agents 0 and 2 share the desired point \\[0, 0\\]"):
        Scenario.from_dict({"formation": {"shape": [[0.0, 0.0], [1, 0.6], [-0.0, -0.0]]}})
    with pytest.raises(ValueError, match="agents 0 and 1 have desired points .* closer than"):
        Scenario.from_dict({"formation": {"shape": [[5, 5], [5, 5 + 1e-10], [1, 0]]}})
    # far apart and near apart at large coordinates are fine
    Scenario.from_dict({"formation": {"shape": [[0, 0], [1, 0.6], [1e6, 0], [1e6, 1e-3]]}})


def test_duplicate_check_at_the_largest_agent_count():
    # collinear and tightly packed: every point shares its abscissa's neighbourhood
    n = 100_000
    # (1e-3 m apart: in contact at the default contact distance, so that check is off here)
    shape = np.stack([np.arange(n) * 1e-3, np.zeros(n)], axis=1)
    sim = {"contact_distance": 0.0}
    assert Scenario.from_dict({"formation": {"shape": shape}, "sim": sim}).n == n
    shape[-1] = shape[12345]
    with pytest.raises(ValueError, match=f"agents 12345 and {n - 1} share"):
        Scenario.from_dict({"formation": {"shape": shape}, "sim": sim})
