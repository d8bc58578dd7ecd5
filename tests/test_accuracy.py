"""The engine against an independent stiff reference (scipy Radau, rtol = atol = 1e-10).

At the default settings (dt = 0.05 s, ARK4(3)6L, rtol = atol = 1e-6) the engine's trajectory — its
dense output, the cubic Hermite interpolant between accepted substeps, compared every
1 ms — stays within 1e-3 m of the reference over the whole episode, up to the first time
the reference comes within 5 mm of an obstacle boundary. Cases: every scenario in
examples/scenarios/ (the paper's figures), hand-made ones (6-9 agents, unequal masses,
per-link gains, avoidance on every agent, gains up to 40) and one random field of every
formation preset × field preset at its tuned gains (the first field of each preset in
``benchmarks/accuracy.py``, which runs more of them).

Runs whose agents do enter an obstacle are run too: the spec only asks that they go on (ν
is bounded by its floor g/d_min), that the cost of the contact stays bounded and that the
metrics record the penetration, between samples included.

Run with ``-s`` to see the measured error of every case.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")

from fvsa_env import (  # noqa: E402
    Scenario,
    presets,  # noqa: E402
    simulate,
)
from fvsa_env.gains import tuned_gains  # noqa: E402
from fvsa_env.testing.reference import (  # noqa: E402
    CONTACT_MARGIN,
    JUDGE_STEP,
    ReferenceModel,
    dense_reference,
    obstacle_clearance,
    reference_trajectory,
    sample_times,
)
from tests.helpers.common import SCENARIOS  # noqa: E402

DURATION = 20.0
TOL = 1e-3  # m: the accuracy the defaults are chosen to meet
FORMATIONS = presets.FORMATIONS
FIELDS = presets.OBSTACLE_FIELDS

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


def _random_cases() -> list[tuple[str, Scenario]]:
    out = []
    for p, (fo, fi) in enumerate((fo, fi) for fo in FORMATIONS for fi in FIELDS):
        seed = 3_000_000 + 1000 * p
        s = Scenario.random(seed, formation=fo, field=fi, controller=tuned_gains(fo, fi))
        out.append((f"{fo}-{fi}-{seed}", s))
    # A pass 4.7 cm from a boundary that amplifies the error made before it about 400-fold:
    # the case that sets the default tolerances (1e-6 misses the bound on it).
    # (at the gains it was found with, before wedge/gap had tuned gains of its own)
    s = Scenario.random(
        3_007_001,
        formation="wedge",
        field="gap",
        controller={"nu_gain": 5.0, "alpha": 0.5, "b": 0.5},
    )
    out.append(("wedge-gap-3007001-close-pass", s))
    return out


HAND = _example_cases() + [(k, Scenario.from_dict(v)) for k, v in EXTRA.items()]
RANDOM = _random_cases()
CASES = HAND + RANDOM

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
        print("\nmax position error against Radau (rtol = atol = 1e-10):")
        for k, v in RESULTS.items():
            print(f"  {k:<{w}}  {v:.2e} m")


def _clearance(positions: np.ndarray, obstacles: np.ndarray) -> float:
    if len(obstacles) == 0:
        return float("inf")
    d = np.linalg.norm(positions[:, :, None, :] - obstacles[None, None, :, :2], axis=3)
    return float((d - obstacles[None, None, :, 2]).min())


def _compare(s: Scenario) -> tuple[float, object, np.ndarray, np.ndarray, ReferenceModel]:
    """Engine vs Radau at the dt samples over DURATION (no cut at contacts)."""
    r = simulate(s, duration=DURATION)
    t, pos, vel, model = reference_trajectory(s.to_dict(), list(s.coleaders), duration=DURATION)
    assert r.positions.shape == pos.shape
    assert np.array_equal(r.t, t)
    err = float(np.abs(r.positions - pos).max())
    return err, r, pos, vel, model


def _judge(s: Scenario) -> tuple[float, float, object, np.ndarray, np.ndarray]:
    """Largest distance between engine and Radau positions every 1 ms, up to the first 5 mm
    approach of the reference: (error, judged until, rollout, times, reference)."""
    r = simulate(s, dense=True)
    times = np.arange(int(round(r.t[-1] / JUDGE_STEP)) + 1) * JUDGE_STEP
    tj, ref, _ = dense_reference(s.to_dict(), list(s.coleaders), times)
    err = float(np.linalg.norm(r.interpolate(tj) - ref, axis=2).max())
    return err, float(tj[-1]), r, tj, ref


# ---------------------------------------------------------------------------- tests


@pytest.mark.parametrize(("name", "scenario"), CASES, ids=[c[0] for c in CASES])
def test_matches_reference(name, scenario):
    err, until, r, tj, ref = _judge(scenario)
    RESULTS[name] = err
    print(f"\n{name}: max |q_engine - q_radau| = {err:.2e} m up to t = {until:.3f} s")
    assert np.all(np.isfinite(r.positions))
    assert until > 0.5, "judged over less than 0.5 s: the case says nothing"
    obstacles = scenario.obstacles
    if len(obstacles) and until < r.t[-1] - 1e-9:
        # the reference stopped at its first 5 mm approach, less than one judge step after
        # the last judged point: confirm it is one, with the distance an agent covers in a
        # step taken from the reference's own last step (twice it, for the speed change)
        step = float(np.linalg.norm(ref[-1] - ref[-2], axis=1).max()) if len(ref) > 1 else 0.0
        assert _clearance(ref[-1:], obstacles) <= CONTACT_MARGIN + 2.0 * step + 1e-6
    assert err < TOL


#: Cases with an actuator limit that saturates the co-leaders for much of the episode (the
#: reference saturates its right-hand side exactly; the engine on the explicit side).
#: The reference's Jacobian is by finite differences there, which makes a long saturated
#: episode cost minutes of Radau (fig4 at u_max 2: over three): the test keeps a paper case
#: (fast tier) and a random field (slow); `benchmarks/accuracy.py --u-max` judges every
#: paper case and random field with the limit.
SATURATED = [
    pytest.param(
        f"{name}-umax{u:g}",
        dict(CASES)[name].replace(actuator={"u_max": u}),
        id=f"{name}-umax{u:g}",
        marks=[] if k == 0 else [pytest.mark.slow],
    )
    for k, (name, u) in enumerate(
        (
            ("fig3_one_obstacle", 3.0),
            (RANDOM[0][0], 4.0),
        )
    )
]


@pytest.mark.parametrize(("name", "scenario"), SATURATED)
def test_matches_reference_with_saturation(name, scenario):
    err, until, r, _, _ = _judge(scenario)
    RESULTS[name] = err
    frac = r.metrics["saturated_fraction"]
    print(
        f"\n{name}: max |q_engine - q_radau| = {err:.2e} m up to t = {until:.3f} s, saturated {frac:.2f}"
    )
    assert until > 0.5
    assert frac > 0.05, "the limit is hardly reached: the case says nothing"
    assert err < TOL


def test_dense_output_passes_through_the_samples():
    s = dict(CASES)["fig3_one_obstacle"]
    r = simulate(s, dense=True)
    assert np.array_equal(r.positions, simulate(s).positions)
    assert np.allclose(r.interpolate(r.t), r.positions, rtol=0, atol=1e-12)
    assert len(r.dense_t) == r.substeps + 1
    assert np.all(np.diff(r.dense_t) > 0)
    assert r.substeps_per_step.shape == (len(r.t) - 1,)
    assert int(r.substeps_per_step.sum()) == r.substeps == r.metrics["substeps_total"]
    assert r.metrics["rejected_steps"] >= 0


def test_tighter_tolerances_are_more_accurate():
    """The tolerances are the accuracy knob: 100× tighter gives a clearly smaller error."""
    s = dict(CASES)["fig5_two_close_obstacles"]
    tj = None
    errs, subs = [], []
    for tol in (1e-4, 1e-6, 1e-8):
        r = simulate(s.replace(sim={"rtol": tol, "atol": tol}), dense=True)
        if tj is None:
            times = np.arange(int(round(r.t[-1] / JUDGE_STEP)) + 1) * JUDGE_STEP
            tj, ref, _ = dense_reference(s.to_dict(), list(s.coleaders), times)
        errs.append(float(np.linalg.norm(r.interpolate(tj) - ref, axis=2).max()))
        subs.append(r.substeps)
    print(f"\nerrors {errs}, substeps {subs}")
    assert errs[0] > 5 * errs[1] > 25 * errs[2]
    assert subs[0] < subs[1] < subs[2]


def test_penetration_between_samples_is_seen():
    """Fig. 5 at the paper's g = 1 dips about 4 mm into an obstacle between two samples:
    every sample is outside, the metrics (and the dense output) are not."""
    s = Scenario.load(SCENARIOS / "fig5_two_close_obstacles.toml").replace(
        controller={"nu_gain": 1.0}
    )
    r = simulate(s, dense=True)
    assert _clearance(r.positions, s.obstacles) > 0.0  # all samples outside
    fine = r.interpolate(np.arange(int(r.t[-1] / 1e-4) + 1) * 1e-4)
    dense_min = _clearance(fine, s.obstacles)
    m = r.metrics
    assert dense_min < 0.0
    assert m["min_obstacle_clearance"] < 0.0
    assert m["obstacle_contacts"] >= 1
    # the metric is the minimum of the same interpolant, found by search (finer than 0.1 ms)
    assert dense_min - 1e-5 < m["min_obstacle_clearance"] <= dense_min + 1e-6


def test_pair_contact_between_samples_is_seen():
    """Two agents (no springs worth the name) cross each other's path between samples."""
    s = Scenario.from_dict(
        {
            "formation": {"shape": [[0.0, 0.0], [3.0, 0.0]], "stiffness": 1e-6, "damping": 1e-6},
            "start": {
                "positions": [[-5.0, 0.0], [5.0, 0.04]],
                "velocities": [[40.0, 0.0], [-40.0, 0.0]],
            },
            "controller": {"alpha": 1e-3, "b": 1e-3},
            "sim": {"duration": 0.5, "dt": 0.05, "contact_distance": 0.1},
        }
    )
    r = simulate(s, dense=True)
    gap_samples = np.linalg.norm(r.positions[:, 0] - r.positions[:, 1], axis=1).min()
    fine = r.interpolate(np.arange(int(r.t[-1] / 1e-5) + 1) * 1e-5)
    gap_dense = np.linalg.norm(fine[:, 0] - fine[:, 1], axis=1).min()
    assert gap_samples > 0.1 > gap_dense
    assert r.metrics["agent_contacts"] == 1
    # the metric is the minimum of the same interpolant, found by search (finer than 10 µs)
    assert gap_dense - 1e-5 < r.metrics["min_pair_distance"] <= gap_dense + 1e-6


def test_runs_through_a_contact_go_on():
    """Agents cross an obstacle (ν saturated at g/d_min inside): the run stays finite and
    converges; the cost bound inside a contact is checked in the Rust tests."""
    s = Scenario.load(SCENARIOS / "example.toml")  # g = 1: agents cross the obstacle
    for g in (1.0, 40.0):
        r = simulate(s.replace(controller={"nu_gain": g}))
        assert np.all(np.isfinite(r.positions))
        assert r.metrics["final_goal_error"] < 0.05


def test_substep_limit_is_an_error_not_a_truncation():
    s = dict(CASES)["fig3_one_obstacle"]
    with pytest.raises(ValueError, match="sim.max_substep"):
        simulate(s.replace(sim={"max_substep": 1e-9}))


def test_rotation_step_is_replaced_by_tolerances():
    d = dict(CASES)["fig3_one_obstacle"].to_dict()
    d["sim"]["rotation_step"] = 0.01
    with pytest.raises(ValueError, match=r"sim\.rotation_step.*sim\.rtol and sim\.atol"):
        Scenario.from_dict(d)


@pytest.mark.parametrize("key", ["rtol", "atol", "atol_velocity"])
@pytest.mark.parametrize("value", [0.0, -1e-6, float("nan")])
def test_tolerances_must_be_positive(key, value):
    d = dict(CASES)["fig3_one_obstacle"].to_dict()
    d["sim"][key] = value
    with pytest.raises(ValueError, match=f"sim.{key}"):
        Scenario.from_dict(d)


def test_velocity_tolerance_weights_only_the_velocities():
    """sim.atol_velocity is the atol of the velocity components: equal to sim.atol it is the
    same error test (the same bits); looser, the step is set by the positions' error and
    takes fewer substeps, the path staying within a few atol_velocity·dt of the tight one."""
    s = dict(CASES)["fig3_one_obstacle"]
    base = simulate(s)
    same = simulate(s.replace(sim={"atol_velocity": s.to_dict()["sim"]["atol"]}))
    assert np.array_equal(base.positions, same.positions)
    assert base.substeps == same.substeps
    loose = s.replace(sim={"atol_velocity": 1e-4})
    assert loose.to_dict()["sim"]["atol_velocity"] == 1e-4
    r = simulate(loose)
    assert r.substeps < 0.75 * base.substeps
    assert 0 < np.abs(r.positions - base.positions).max() < 1e-4


def test_an_unknown_method_is_refused_by_name():
    d = dict(CASES)["fig3_one_obstacle"].to_dict()
    d["sim"]["method"] = "ark6"
    with pytest.raises(ValueError, match=r"sim\.method.*unknown integrator method \"ark6\""):
        Scenario.from_dict(d)


@pytest.mark.parametrize("method", ["ark3", "ark5"])
def test_every_method_meets_the_reference(method):
    """fig3 with the other pairs than the default (ark4): the rollout's dense output against
    the Radau reference within the accuracy bound, and the pair is another trajectory."""
    s = dict(CASES)["fig3_one_obstacle"]
    r = simulate(s.replace(sim={"method": method}), dense=True)
    base = simulate(s, dense=True)
    assert not np.array_equal(r.positions, base.positions)
    times = np.arange(int(round(r.t[-1] / JUDGE_STEP)) + 1) * JUDGE_STEP
    tj, ref, _ = dense_reference(s.to_dict(), list(s.coleaders), times)
    err = np.linalg.norm(r.interpolate(tj) - ref, axis=2).max()
    assert err <= 1e-3, err


#: A pentagon/medium field of ``benchmarks/accuracy.py --contacts`` whose formation crosses an
#: obstacle 0.82 m deep; the ARS(2,2,2) contact substeps, without error test, leave its depth
#: 15 cm and its path after the contact 30 cm off the reference.
CONTACT_FIELD = ("pentagon", "medium", 3_101_001)


def _contact_errors(s: Scenario) -> tuple[float, float, float]:
    """(reference depth, depth error, largest position error after the reference's first
    entry) of the engine on ``s``, every 1 ms against Radau over the whole episode."""
    r = simulate(s, dense=True)
    times = np.arange(int(round(r.t[-1] / JUDGE_STEP)) + 1) * JUDGE_STEP
    _, ref, model = dense_reference(s.to_dict(), list(s.coleaders), times, until_approach=False)
    c_ref, eng = obstacle_clearance(model, ref), r.interpolate(times)
    first = int(np.argmax(c_ref < 0.0))
    assert c_ref[first] < 0.0, "the reference does not enter an obstacle"
    path = float(np.linalg.norm(eng - ref, axis=2)[first:].max())
    depth = float(c_ref.min())
    return depth, abs(float(obstacle_clearance(model, eng).min()) - depth), path


def test_contacts_match_the_reference():
    """Inside an obstacle the error test goes on (at sim.contact_tol_scale times the
    tolerances): the penetration depth and the path after the contact are within 1 cm or 5 %
    of the depth of the Radau reference; the ARS contact substeps (no error test) are not."""
    fo, fi, seed = CONTACT_FIELD
    s = Scenario.random(seed, formation=fo, field=fi, controller=tuned_gains(fo, fi))
    depth, depth_err, path_err = _contact_errors(s)
    allowed = max(0.01, 0.05 * -depth)
    assert depth < -0.5
    assert depth_err <= allowed and path_err <= allowed, (depth, depth_err, path_err)
    _, ars_depth_err, ars_path_err = _contact_errors(s.replace(sim={"contact_scheme": "ars"}))
    assert max(ars_depth_err, ars_path_err) > allowed, (ars_depth_err, ars_path_err)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("contact_scheme", "rk4", r"sim\.contact_scheme.*unknown contact scheme \"rk4\""),
        ("contact_scheme", 1.0, r"sim\.contact_scheme"),
        ("contact_tol_scale", 0.0, r"sim\.contact_tol_scale.*got 0"),
        ("contact_tol_scale", float("inf"), r"sim\.contact_tol_scale"),
    ],
)
def test_bad_contact_settings_are_refused_by_name(key, value, match):
    d = dict(CASES)["fig3_one_obstacle"].to_dict()
    d["sim"][key] = value
    with pytest.raises((ValueError, TypeError), match=match):
        Scenario.from_dict(d)


def test_contact_settings_round_trip_and_reach_the_engine():
    """The contact settings survive to_dict/from_dict, and a contact's tolerance changes the
    trajectory of a run through an obstacle only (fig3 has no contact: the same bits)."""
    fo, fi, seed = CONTACT_FIELD
    s = Scenario.random(seed, formation=fo, field=fi, controller=tuned_gains(fo, fi))
    t = s.replace(sim={"contact_tol_scale": 1.0, "contact_scheme": "ark"})
    assert Scenario.from_dict(t.to_dict()).to_dict()["sim"]["contact_tol_scale"] == 1.0
    a, b = simulate(s), simulate(t)
    assert not np.array_equal(a.positions, b.positions)
    assert b.substeps > a.substeps
    fig3 = dict(CASES)["fig3_one_obstacle"]
    assert np.array_equal(
        simulate(fig3).positions,
        simulate(fig3.replace(sim={"contact_tol_scale": 1.0})).positions,
    )


def test_negative_zero_shape_gives_the_same_dynamics():
    """−0.0 and 0.0 are the same coordinate: same chains, same trajectory."""
    shape = [[0.0, 1.0], [0.0, 0.0], [1.0, 0.0], [-1.0, 0.5], [0.5, 2.0]]
    neg = [[-0.0, 1.0], [0.0, -0.0], [1.0, 0.0], [-1.0, 0.5], [0.5, 2.0]]
    base = {"start": {"center": [-8.0, -3.0]}, "sim": {"duration": 5.0}}
    a = simulate(Scenario.from_dict({**base, "formation": {"shape": shape}}))
    b = simulate(Scenario.from_dict({**base, "formation": {"shape": neg}}))
    assert np.array_equal(a.positions, b.positions)


@pytest.mark.parametrize(("name", "stem", "gain"), TOUCHING, ids=[c[0] for c in TOUCHING])
def test_touching_runs_go_on(name, stem, gain):
    """Agents cross an obstacle boundary (nu reaches its floor g/d_min): the run goes on,
    stays finite, still converges, and the metrics record the penetration. The error
    against Radau is printed only here (test_contacts_match_the_reference judges a contact)."""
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
