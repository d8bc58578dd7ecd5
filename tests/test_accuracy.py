"""The engine against an independent stiff reference (scipy Radau, rtol 1e-9, atol 1e-10).

Issue 2: at the default settings (dt = 0.05 s, max_substep = 0.01 s) positions stay within
1e-3 m of the reference over 20 s, on every scenario in examples/scenarios/ and on others
like them (6-9 agents, obstacles on and off the path, nu_gain up to 40), as long as no
agent touches an obstacle. Each case asserts that it does not touch (the engine's metric,
a finer dt = 0.01 s sampling, and the reference path all show a positive clearance).
Runs that do touch are run too: the spec only asks that they go on (nu is bounded by its
floor g/d_min) and that the metrics record the penetration; their error against Radau is
printed, not bounded (it depends on how the integrator resolves the kink of |rho - r| and
the 1/d_min plateau, and moved between 1e-4 and 1e-1 m across engine builds).

Run with ``-s`` to see the measured error of every case.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("scipy")

from fvsa_env import Scenario, simulate  # noqa: E402
from fvsa_env.reference import ReferenceModel, reference_trajectory, sample_times  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "examples" / "scenarios"
DURATION = 20.0
TOL = 1e-3  # m, the bound

#: gain used for example.toml, whose nu_gain = 1 lets agents cross its obstacle
EXAMPLE_SAFE_GAIN = 20.0

# ---------------------------------------------------------------------------- cases

EXTRA = {
    # 6 agents (5 co-leaders), two obstacles off the straight path, g = 40
    "n6-offpath-g40": {
        "formation": {
            "shape": [
                [1.54, 2.85],
                [0.43, 2.85],
                [0.94, 1.27],
                [2.48, 1.23],
                [1.65, 0.08],
                [0.99, 2.37],
            ],
        },
        "start": {"center": [-10.0, -6.0]},
        "controller": {"nu_gain": 40.0},
        "obstacles": [
            {"center": [-4.0, -5.5], "radius": 1.0},
            {"center": [-7.0, 0.5], "radius": 0.8},
        ],
    },
    # 7 agents (2 interior), one obstacle on the path, g = 30
    "n7-onpath-g30": {
        "formation": {
            "shape": [
                [0.78, 0.9],
                [2.44, 0.28],
                [1.8, 2.19],
                [0.56, 0.17],
                [0.82, 1.97],
                [1.69, 0.45],
                [2.9, 2.05],
            ],
        },
        "start": {"center": [-12.0, -9.0]},
        "controller": {"nu_gain": 30.0},
        "obstacles": [{"center": [-6.5, -4.5], "radius": 1.0}],
    },
    # 8 agents with unequal masses, two obstacles, g = 10
    "n8-masses-g10": {
        "formation": {
            "shape": [
                [0.26, 0.71],
                [2.4, 1.75],
                [0.28, 1.3],
                [1.44, 0.48],
                [2.2, 0.34],
                [1.17, 1.55],
                [2.21, 2.87],
                [0.85, 1.95],
            ],
            "mass": [1.0, 1.5, 0.8, 1.2, 1.0, 2.0, 0.9, 1.1],
        },
        "start": {"center": [-11.0, -7.0]},
        "controller": {"nu_gain": 10.0},
        "obstacles": [
            {"center": [-7.0, -1.5], "radius": 1.2},
            {"center": [-2.5, -7.5], "radius": 1.0},
        ],
    },
    # 9 agents, initial velocities, avoidance on every agent, three obstacles, g = 15
    "n9-avoid-all-g15": {
        "formation": {
            "shape": [
                [3.3, 1.79],
                [3.42, 0.28],
                [2.13, 1.32],
                [2.81, 0.61],
                [1.51, 2.76],
                [3.44, 1.29],
                [3.39, 3.25],
                [0.62, 2.13],
                [2.47, 3.3],
            ],
        },
        "start": {
            "center": [-12.0, -8.0],
            "velocities": [
                [0.5, -0.6],
                [0.3, 0.1],
                [-0.2, 0.4],
                [0.0, 0.7],
                [-0.8, 0.2],
                [0.4, 0.4],
                [0.1, -0.3],
                [0.6, 0.0],
                [-0.3, -0.5],
            ],
        },
        "controller": {"nu_gain": 15.0, "avoid": "all"},
        "obstacles": [
            {"center": [-5.5, -1.0], "radius": 1.0},
            {"center": [-3.0, -7.0], "radius": 1.5},
            {"center": [4.0, 3.0], "radius": 0.7},
        ],
    },
    # 6 agents, per-link K and C, other alpha and b, goal off the origin, g = 40
    "n6-perlink-g40": {
        "formation": {
            "shape": [
                [2.42, 2.42],
                [1.55, 0.86],
                [0.16, 1.15],
                [1.23, 0.14],
                [0.15, 3.0],
                [1.3, 2.92],
            ],
            "stiffness": {"x": [5500.0, 3000.0, 8000.0, 5500.0, 4000.0], "y": [5500.0] * 5},
            "damping": {"x": [12000.0] * 5, "y": [9000.0, 12000.0, 15000.0, 12000.0, 10000.0]},
        },
        "start": {"center": [-9.0, -10.0]},
        "goal": {"center": [1.0, 1.0]},
        "controller": {"nu_gain": 40.0, "alpha": 1.5, "b": 0.8},
        "obstacles": [{"center": [-4.0, -5.0], "radius": 1.0}],
    },
    # shared abscissas and ordinates (zero-rest-length links), g = 25
    "shared-abscissa-g25": {
        "formation": {
            "shape": [[0.0, 0.0], [0.0, 1.0], [1.0, 0.5], [2.0, 0.5], [1.0, 1.5], [0.5, 2.2]],
        },
        "start": {"center": [-12.0, -9.0]},
        "controller": {"nu_gain": 25.0},
        "obstacles": [{"center": [-6.8, -3.5], "radius": 0.9}],
    },
}


def _example_cases() -> list[tuple[str, Scenario]]:
    out = []
    for p in sorted(SCENARIOS.glob("*.toml")):
        s = Scenario.load(p)
        if p.stem == "example":
            s = s.replace(controller={"nu_gain": EXAMPLE_SAFE_GAIN})
            out.append((f"{p.stem}-g{EXAMPLE_SAFE_GAIN:g}", s))
        else:
            out.append((p.stem, s))
    return out


CASES = _example_cases() + [(k, Scenario.from_dict(v)) for k, v in EXTRA.items()]

# the paper's g = 1 on the obstacle figures: agents do enter the obstacles here
TOUCHING = [
    ("example-g1", "example", 1.0),
    ("fig3-g1", "fig3_one_obstacle", 1.0),
    ("fig3-g5", "fig3_one_obstacle", 5.0),
    ("fig4-g1", "fig4_two_distant_obstacles", 1.0),
]

RESULTS: dict[str, float] = {}


@pytest.fixture(scope="module", autouse=True)
def _summary():
    yield
    if RESULTS:
        w = max(len(k) for k in RESULTS)
        print("\nmax position error against Radau (rtol 1e-9), 20 s:")
        for k, v in RESULTS.items():
            print(f"  {k:<{w}}  {v:.2e} m")


def _clearance(positions: np.ndarray, obstacles: np.ndarray) -> float:
    if len(obstacles) == 0:
        return float("inf")
    d = np.linalg.norm(positions[:, :, None, :] - obstacles[None, None, :, :2], axis=3)
    return float((d - obstacles[None, None, :, 2]).min())


def _compare(s: Scenario) -> tuple[float, object, np.ndarray, np.ndarray, ReferenceModel]:
    r = simulate(s, duration=DURATION)
    t, pos, vel, model = reference_trajectory(s.to_dict(), list(s.coleaders), duration=DURATION)
    assert r.positions.shape == pos.shape
    assert np.array_equal(r.t, t)
    err = float(np.abs(r.positions - pos).max())
    return err, r, pos, vel, model


# ---------------------------------------------------------------------------- tests


@pytest.mark.parametrize(("name", "scenario"), CASES, ids=[c[0] for c in CASES])
def test_matches_reference(name, scenario):
    err, r, pos, _, model = _compare(scenario)
    RESULTS[name] = err
    print(f"\n{name}: max |q_engine - q_radau| = {err:.2e} m")
    obstacles = scenario.obstacles
    if len(obstacles):
        # the comparison is only claimed for runs where no agent touches an obstacle
        assert r.metrics["min_obstacle_clearance"] > 0.0, r.metrics
        assert simulate(scenario, duration=DURATION, dt=0.01).metrics["min_obstacle_clearance"] > 0
        assert _clearance(pos, obstacles) > 0.0
    assert list(model.coleaders) == [int(i) for i in r.coleaders]
    assert np.all(np.isfinite(r.positions))
    assert err < TOL


@pytest.mark.parametrize(("name", "stem", "gain"), TOUCHING, ids=[c[0] for c in TOUCHING])
def test_touching_runs_go_on(name, stem, gain):
    """Agents cross an obstacle boundary (nu reaches its floor g/d_min): the run goes on,
    stays finite, still converges, and the metrics record the penetration. The error
    against Radau is printed only (no accuracy is claimed for such runs)."""
    s = Scenario.load(SCENARIOS / f"{stem}.toml").replace(controller={"nu_gain": gain})
    err, r, pos, _, _ = _compare(s)
    RESULTS[f"{name} (touching, not bounded)"] = err
    print(f"\n{name} (touching): max error {err:.2e} m")
    m = r.metrics
    assert np.all(np.isfinite(r.positions)) and np.all(np.isfinite(r.controls))
    assert m["min_obstacle_clearance"] < 0.0
    assert m["obstacle_contacts"] > 0
    assert (
        m["obstacle_contacts"] == m["obstacle_contacts_coleaders"] + m["obstacle_contacts_interior"]
    )
    assert m["final_goal_error"] < 0.05
    # the reference agrees that the run penetrates
    assert _clearance(pos, s.obstacles) < 0.0


@pytest.mark.parametrize(
    ("duration", "dt"), [(20.0, 0.05), (1.0, 0.3), (0.7, 0.1), (2.0, 0.1), (0.5, 0.5), (3.0, 0.07)]
)
def test_sample_times_are_k_dt(duration, dt):
    s = Scenario.load(SCENARIOS / "fig3_one_obstacle.toml")
    r = simulate(s, duration=duration, dt=dt)
    steps = int(np.floor(duration / dt + 1e-9))
    assert len(r.t) == steps + 1
    assert np.array_equal(r.t, np.arange(steps + 1) * dt)
    assert np.array_equal(r.t, sample_times(duration, dt))
    for a in (r.positions, r.velocities, r.controls):
        assert a.shape == (steps + 1, s.n, 2)
    assert np.array_equal(r.positions[0], s.start_positions)


@pytest.mark.parametrize(
    "name", ["fig3_one_obstacle", "fig5_two_close_obstacles", "n9-avoid-all-g15", "n6-perlink-g40"]
)
def test_controls_match_reference_law(name):
    """``controls[k]`` is u = u_f + u_a + u_r at the sampled state: evaluate the reference
    law at the engine's own states (so trajectory error does not enter)."""
    s = dict(CASES)[name]
    r = simulate(s, duration=DURATION)
    model = ReferenceModel(s.to_dict(), list(s.coleaders))
    for k in (0, 1, 7, 40, 100, 250, len(r.t) - 1):
        q, v = r.positions[k], r.velocities[k]
        y = np.concatenate([q[:, 0], q[:, 1], v[:, 0], v[:, 1]])
        u = model.controls(y)
        diff = float(np.linalg.norm(r.controls[k] - u))
        assert diff <= 1e-6 * float(np.linalg.norm(u)) + 1e-12, (k, diff, np.linalg.norm(u))
