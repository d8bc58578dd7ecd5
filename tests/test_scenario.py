"""Scenario files: round trips (TOML, JSON, dicts), defaults, and every bad input the schema rejects.

Bad input must raise ValueError (TypeError for a wrong type) whose message names the key
(dotted, with list indices) and, where there is one, the bad value — never a panic, never a
silent NaN.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from fvsa_env import Scenario, simulate
from tests.helpers.common import PENTAGON, ROOT, SCENARIOS

EXAMPLES = sorted(SCENARIOS.glob("*.toml"))
NAN = float("nan")
INF = float("inf")


def base() -> dict:
    """A valid five-agent scenario with one obstacle, in the minimal form a user writes."""
    return {
        "formation": {"shape": copy.deepcopy(PENTAGON)},
        "start": {"center": [-12.0, -9.0]},
        "obstacles": [{"center": [-6.0, -4.5], "radius": 1.0}],
    }


def with_(path: str, value, d: dict | None = None) -> dict:
    """``base()`` with ``value`` at the dotted ``path`` (``obstacles.0.radius`` indexes lists)."""
    d = base() if d is None else d
    node = d
    parts = path.split(".")
    for p in parts[:-1]:
        if isinstance(node, list):
            node = node[int(p)]
        else:
            node = node.setdefault(p, {})
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return d


# ---------------------------------------------------------------------------- round trips

# variants exercising every form of every key
VARIANTS = {
    "minimal": {"formation": {"shape": [[0.0, 0.0], [1.0, 0.0]]}},
    "base": base(),
    "all-forms": {
        "name": "all forms",
        "formation": {
            "shape": [[0.0, 0.0], [1.0, 1.0 / 3.0], [2.0, -0.25], [0.5, 1.5], [1.25, 0.1 + 0.2]],
            "mass": [1.0, 2.5, 0.7, 1e-3, 3.0],
            "stiffness": {"x": [5500.0, 4000.0, 3000.5, 6000.0], "y": [1.0, 2.0, 3.0, 4.0]},
            "damping": {"x": [12000.0, 1.0, 2.0, 3.0], "y": [5.0, 6.0, 7.0, 8.5]},
            "coleaders": [4, 0, 2],
        },
        "start": {
            "positions": [
                [-12.0, -9.0],
                [-11.0, -8.7],
                [-10.0, -9.3],
                [-11.5, -7.5],
                [-10.7, -8.6],
            ],
            "velocities": [[0.1, 0.0], [0.0, -0.2], [1e-9, 0.0], [0.0, 0.0], [-0.3, 0.4]],
        },
        "goal": {"center": [0.5, -0.25]},
        "controller": {"alpha": 0.5, "b": 2.0, "nu_gain": 0.0, "avoid": "all", "nu_d_min": 0.05},
        "obstacles": [
            {"center": [-6.0, -4.5], "radius": 1.0},
            {"center": [-3.0, -1.0], "radius": 0.123456789},
        ],
        "sensing": {"range": 4.5},
        "actuator": {"u_max": 2.5},
        "sim": {"duration": 7.5, "dt": 0.025, "max_substep": 0.005, "contact_distance": 0.0},
    },
    "avoid-none": with_("controller.avoid", "none"),
    "shared-abscissa": {"formation": {"shape": [[0.0, 0.0], [0.0, 1.0], [1.0, 0.5], [2.0, 0.2]]}},
}
ROUND_TRIP = [(k, v) for k, v in VARIANTS.items()] + [(p.stem, p) for p in EXAMPLES]


def _make(spec) -> Scenario:
    return Scenario.load(spec) if isinstance(spec, Path) else Scenario.from_dict(spec)


def test_the_examples_are_package_data_named_and_linked_from_examples():
    import fvsa_env

    names = fvsa_env.scenarios.names()
    assert names == [p.stem for p in EXAMPLES]
    short = fvsa_env.scenarios.aliases()
    assert short == {
        "fig2": "fig2_recovery",
        "fig3": "fig3_one_obstacle",
        "fig4": "fig4_two_distant_obstacles",
        "fig5": "fig5_two_close_obstacles",
    }
    for name in names:
        p = SCENARIOS / f"{name}.toml"
        assert fvsa_env.scenarios.path(f"{name}.toml") == p
        for given in (name, *(k for k, v in short.items() if v == name)):
            assert fvsa_env.scenarios.path(given) == p
            assert Scenario.load(given) == Scenario.load(p)
        # examples/scenarios/ holds a link to each file, not a copy (one source of truth)
        link = ROOT / "examples" / "scenarios" / f"{name}.toml"
        assert link.is_symlink() and link.resolve() == p.resolve()
    assert sorted(p.name for p in (ROOT / "examples" / "scenarios").iterdir()) == [
        f"{n}.toml" for n in names
    ]
    assert Scenario.load("fig3").to_dict()["controller"]["nu_gain"] == 20.0
    with pytest.raises(
        FileNotFoundError, match="'fig9'.*shipped: example, fig2_recovery \\(fig2\\)"
    ):
        Scenario.load("fig9")
    with pytest.raises(FileNotFoundError, match="fig9"):
        fvsa_env.scenarios.path("fig9")
    # a name with a suffix or a folder is a path, never a shipped scenario
    with pytest.raises(FileNotFoundError, match="fig3.toml'?: no such file"):
        Scenario.load("./fig3.toml")


def test_examples_exist():
    stems = {p.stem for p in EXAMPLES}
    for s in (
        "example",
        "fig2_recovery",
        "fig3_one_obstacle",
        "fig4_two_distant_obstacles",
        "fig5_two_close_obstacles",
    ):
        assert s in stems


@pytest.mark.parametrize(("label", "spec"), ROUND_TRIP, ids=[k for k, _ in ROUND_TRIP])
@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_file_round_trip(tmp_path, label, spec, suffix):
    s = _make(spec)
    p = tmp_path / f"scn{suffix}"
    s.save(p)
    back = Scenario.load(p)
    assert back == s
    assert back.to_dict() == s.to_dict()
    # saving again gives the same text (a fixed point)
    p2 = tmp_path / f"again{suffix}"
    back.save(p2)
    assert p2.read_text() == p.read_text()


@pytest.mark.parametrize(("label", "spec"), ROUND_TRIP, ids=[k for k, _ in ROUND_TRIP])
def test_dict_round_trip(label, spec):
    s = _make(spec)
    d = s.to_dict()
    assert Scenario.from_dict(d) == s
    # to_dict is a fresh dict each call: mutating it does not touch the scenario
    d["formation"]["shape"][0][0] = 123.0
    assert s.to_dict() != d
    # through real JSON text too (the floats survive exactly)
    assert Scenario.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    assert Scenario.from_text(s.to_text("toml"), "toml") == s
    assert Scenario.from_text(s.to_text("json"), "json") == s


def test_exact_floats_survive():
    s = Scenario.from_dict(VARIANTS["all-forms"])
    d = s.to_dict()
    assert d["formation"]["shape"][1][1] == 1.0 / 3.0
    assert d["formation"]["shape"][4][1] == 0.1 + 0.2
    assert d["obstacles"][1]["radius"] == 0.123456789
    assert d["start"]["velocities"][2][0] == 1e-9


DEFAULTS = {
    "formation": {"mass": 1.0, "stiffness": 5500.0, "damping": 12000.0, "coleaders": "hull"},
    "start": {"center": [0.0, 0.0]},
    "goal": {"center": [0.0, 0.0]},
    "controller": {
        "alpha": 1.0,
        "b": 1.0,
        "nu_gain": 1.0,
        "avoid": "coleaders",
        "nu_d_min": 0.01,
    },
    "sim": {
        "duration": 20.0,
        "dt": 0.05,
        "max_substep": 0.05,
        "rtol": 1e-6,
        "atol": 1e-6,
        "method": "ark4",
        "contact_distance": 0.1,
    },
}


def test_to_dict_fills_every_default():
    d = Scenario.from_dict({"formation": {"shape": PENTAGON}}).to_dict()
    assert d["formation"]["shape"] == PENTAGON
    for section, values in DEFAULTS.items():
        for key, value in values.items():
            assert d[section][key] == value, f"{section}.{key}"
    assert d["start"] == {"center": [0.0, 0.0]}  # no velocities unless given
    assert d["obstacles"] == []
    assert set(d) == {"formation", "start", "goal", "controller", "obstacles", "sim"}
    # every key the engine fills in is accepted back (nothing extra, nothing missing)
    assert Scenario.from_dict(d).to_dict() == d


def _keys(d: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in d.items():
        out.add(prefix + k)
        if isinstance(v, dict):
            out |= _keys(v, prefix + k + ".")
    return out


def test_example_file_documents_every_key():
    """examples/scenarios/example.toml is the annotated key reference: every key that
    to_dict produces (plus the optional ones) appears in it, set or commented out."""
    import re

    text = (SCENARIOS / "example.toml").read_text()
    d = Scenario.from_dict(VARIANTS["all-forms"]).to_dict()
    keys = {k.split(".")[-1] for k in _keys(d) if k.split(".")[0] != "obstacles"} | {
        "center",
        "radius",
        "obstacles",
    }
    keys -= {"x", "y"}  # the per-axis link form is described in a comment
    missing = [k for k in sorted(keys) if not re.search(rf"^\s*#?\s*\[*{k}\b", text, re.M)]
    assert not missing, f"example.toml does not document {missing}"
    # and it is itself a valid scenario
    assert Scenario.load(SCENARIOS / "example.toml").n == 5


def test_user_forms_are_kept():
    d = Scenario.from_dict(VARIANTS["all-forms"]).to_dict()
    assert d["name"] == "all forms"
    assert d["formation"]["mass"] == [1.0, 2.5, 0.7, 1e-3, 3.0]
    assert d["formation"]["stiffness"]["x"] == [5500.0, 4000.0, 3000.5, 6000.0]
    assert "positions" in d["start"] and "center" not in d["start"]
    assert d["start"]["velocities"][4] == [-0.3, 0.4]


def test_derived_properties():
    s = Scenario.from_dict(base())
    assert s.n == 5
    assert list(s.coleaders) == [0, 2, 3, 4]
    mean = np.mean(PENTAGON, axis=0)
    assert np.allclose(s.goals, np.asarray(PENTAGON) - mean)
    assert np.allclose(s.start_positions, np.asarray(PENTAGON) - mean + [-12.0, -9.0])
    assert s.obstacles.shape == (1, 3)
    sx, sy = s.chain_orders
    assert list(sx) == [0, 3, 1, 4, 2]
    assert list(sy) == [2, 0, 1, 4, 3]
    assert (s.dt, s.duration) == (0.05, 20.0)


def test_replace_deep_merges():
    s = Scenario.from_dict(base())
    t = s.replace(controller={"nu_gain": 10.0})
    assert t.to_dict()["controller"]["nu_gain"] == 10.0
    assert t.to_dict()["controller"]["alpha"] == 1.0
    assert s.to_dict()["controller"]["nu_gain"] == 1.0
    with pytest.raises(ValueError, match="controller.nu_gain"):
        s.replace(controller={"nu_gain": -1.0})


def test_numpy_inputs_accepted():
    d = {
        "formation": {
            "shape": np.asarray(PENTAGON),
            "mass": np.float64(2.0),
            "stiffness": {"x": np.full(4, 5500.0), "y": np.full(4, 5000.0)},
            "coleaders": np.array([0, 2, 3], dtype=np.int64),
        },
        "start": {"center": np.array([-12.0, -9.0]), "velocities": np.zeros((5, 2))},
        "goal": {"center": (np.float32(0.5), np.int64(1))},
        "controller": {"nu_gain": np.int32(3), "alpha": np.float32(0.5)},
        "obstacles": [{"center": np.array([-6.0, -4.5]), "radius": np.float64(1.0)}],
        "sim": {"duration": np.float64(5.0), "dt": np.float64(0.05)},
    }
    s = Scenario.from_dict(d)
    assert s.to_dict()["formation"]["shape"] == PENTAGON
    assert list(s.coleaders) == [0, 2, 3]
    assert s.to_dict()["goal"]["center"] == [0.5, 1.0]
    assert s == Scenario.from_dict(s.to_dict())


# ---------------------------------------------------------------------------- bad input

P = [[-1.64, -1.18], [0.16, 0.37], [1.76, -1.58], [-0.94, 1.82], [0.86, 0.72]]

# (id, scenario dict, exception, substrings that must all be in the message)
BAD = [
    # agents and rows
    ("one-agent", with_("formation.shape", [[0.0, 0.0]]), ValueError, ["formation.shape", "1"]),
    ("no-agent", with_("formation.shape", []), ValueError, ["formation.shape", "0"]),
    (
        "row-triple",
        with_("formation.shape", [[0, 0, 0], [1, 1, 1]]),
        ValueError,
        ["formation.shape[0]", "[0, 0, 0]"],
    ),
    (
        "row-single",
        with_("formation.shape", [[0.0], [1.0, 1.0]]),
        ValueError,
        ["formation.shape[0]"],
    ),
    ("rows-flat", with_("formation.shape", [0.0, 1.0]), TypeError, ["formation.shape[0]"]),
    ("shape-string", with_("formation.shape", "square"), TypeError, ["formation.shape", "square"]),
    ("shape-missing", {"formation": {}}, ValueError, ["formation.shape", "missing"]),
    ("formation-missing", {"start": {"center": [0, 0]}}, ValueError, ["formation"]),
    (
        "duplicate-point",
        with_("formation.shape", [[0, 0], [1, 1], [0, 0]]),
        ValueError,
        ["formation.shape", "0 and 2", "[0, 0]"],
    ),
    # NaN / inf anywhere
    (
        "shape-nan",
        with_("formation.shape", [[0, 0], [NAN, 1]]),
        ValueError,
        ["formation.shape[1][0]", "nan"],
    ),
    (
        "shape-inf",
        with_("formation.shape", [[0, 0], [1, INF]]),
        ValueError,
        ["formation.shape[1][1]", "inf"],
    ),
    ("mass-nan", with_("formation.mass", NAN), ValueError, ["formation.mass", "nan"]),
    (
        "mass-list-inf",
        with_("formation.mass", [1, 1, INF, 1, 1]),
        ValueError,
        ["formation.mass[2]", "inf"],
    ),
    (
        "stiffness-inf",
        with_("formation.stiffness", INF),
        ValueError,
        ["formation.stiffness", "inf"],
    ),
    (
        "stiffness-axis-nan",
        with_("formation.stiffness", {"x": [1, 1, 1, 1], "y": [1, NAN, 1, 1]}),
        ValueError,
        ["formation.stiffness.y[1]", "nan"],
    ),
    ("damping-nan", with_("formation.damping", NAN), ValueError, ["formation.damping", "nan"]),
    ("start-center-nan", with_("start.center", [NAN, 0.0]), ValueError, ["start.center[0]", "nan"]),
    (
        "start-positions-inf",
        with_("start", {"positions": P[:4] + [[0.86, INF]]}),
        ValueError,
        ["start.positions[4][1]", "inf"],
    ),
    (
        "velocities-nan",
        with_("start.velocities", [[0, 0]] * 4 + [[NAN, 0]]),
        ValueError,
        ["start.velocities[4][0]", "nan"],
    ),
    ("goal-inf", with_("goal.center", [0.0, -INF]), ValueError, ["goal.center[1]", "inf"]),
    (
        "obstacle-center-nan",
        with_("obstacles.0.center", [NAN, -4.5]),
        ValueError,
        ["obstacles[0].center[0]", "nan"],
    ),
    (
        "obstacle-radius-inf",
        with_("obstacles.0.radius", INF),
        ValueError,
        ["obstacles[0].radius", "inf"],
    ),
    ("alpha-nan", with_("controller.alpha", NAN), ValueError, ["controller.alpha", "nan"]),
    ("b-inf", with_("controller.b", INF), ValueError, ["controller.b", "inf"]),
    ("nu-gain-inf", with_("controller.nu_gain", INF), ValueError, ["controller.nu_gain", "inf"]),
    ("nu-d-min-nan", with_("controller.nu_d_min", NAN), ValueError, ["controller.nu_d_min", "nan"]),
    ("dt-nan", with_("sim.dt", NAN), ValueError, ["sim.dt", "nan"]),
    ("duration-inf", with_("sim.duration", INF), ValueError, ["sim.duration", "inf"]),
    # rows not matching n
    ("start-rows", with_("start", {"positions": P[:2]}), ValueError, ["start.positions", "5", "2"]),
    (
        "start-row-pair",
        with_("start", {"positions": P[:4] + [[1.0, 2.0, 3.0]]}),
        ValueError,
        ["start.positions[4]"],
    ),
    (
        "velocity-rows",
        with_("start.velocities", [[0.0, 0.0]] * 6),
        ValueError,
        ["start.velocities", "5", "6"],
    ),
    ("mass-count", with_("formation.mass", [1.0, 1.0]), ValueError, ["formation.mass", "5", "2"]),
    (
        "stiffness-count",
        with_("formation.stiffness", {"x": [1.0] * 3, "y": [1.0] * 4}),
        ValueError,
        ["formation.stiffness.x", "4", "3"],
    ),
    ("start-both", with_("start", {"center": [0, 0], "positions": P}), ValueError, ["start"]),
    # non-positive
    ("mass-zero", with_("formation.mass", 0.0), ValueError, ["formation.mass", "0"]),
    ("mass-negative", with_("formation.mass", -1.0), ValueError, ["formation.mass", "-1"]),
    (
        "mass-list-negative",
        with_("formation.mass", [1, 1, 1, -2.5, 1]),
        ValueError,
        ["formation.mass[3]", "-2.5"],
    ),
    ("stiffness-zero", with_("formation.stiffness", 0.0), ValueError, ["formation.stiffness", "0"]),
    (
        "stiffness-axis-negative",
        with_("formation.stiffness", {"x": [1, 1, 1, -5], "y": [1] * 4}),
        ValueError,
        ["formation.stiffness.x[3]", "-5"],
    ),
    (
        "damping-negative",
        with_("formation.damping", -12000.0),
        ValueError,
        ["formation.damping", "-12000"],
    ),
    (
        "damping-axis-zero",
        with_("formation.damping", {"x": [1] * 4, "y": [1, 0, 1, 1]}),
        ValueError,
        ["formation.damping.y[1]", "0"],
    ),
    ("alpha-zero", with_("controller.alpha", 0.0), ValueError, ["controller.alpha", "0"]),
    ("alpha-negative", with_("controller.alpha", -1.0), ValueError, ["controller.alpha", "-1"]),
    ("b-zero", with_("controller.b", 0), ValueError, ["controller.b", "0"]),
    ("b-negative", with_("controller.b", -0.5), ValueError, ["controller.b", "-0.5"]),
    ("radius-zero", with_("obstacles.0.radius", 0.0), ValueError, ["obstacles[0].radius", "0"]),
    (
        "radius-negative",
        with_("obstacles.0.radius", -1.0),
        ValueError,
        ["obstacles[0].radius", "-1"],
    ),
    ("dt-zero", with_("sim.dt", 0.0), ValueError, ["sim.dt", "0"]),
    ("dt-negative", with_("sim.dt", -0.05), ValueError, ["sim.dt", "-0.05"]),
    ("dt-exceeds-duration", with_("sim.dt", 30.0), ValueError, ["sim.dt", "30"]),
    ("duration-zero", with_("sim.duration", 0.0), ValueError, ["sim.duration", "0"]),
    ("duration-negative", with_("sim.duration", -20.0), ValueError, ["sim.duration", "-20"]),
    ("max-substep-zero", with_("sim.max_substep", 0.0), ValueError, ["sim.max_substep", "0"]),
    ("nu-d-min-zero", with_("controller.nu_d_min", 0.0), ValueError, ["controller.nu_d_min", "0"]),
    (
        "nu-gain-negative",
        with_("controller.nu_gain", -1.0),
        ValueError,
        ["controller.nu_gain", "-1"],
    ),
    (
        "contact-distance-negative",
        with_("sim.contact_distance", -0.1),
        ValueError,
        ["sim.contact_distance", "-0.1"],
    ),
    # unknown keys, at every level
    (
        "unknown-formation-stifness",
        with_("formation.stifness", 5500.0),
        ValueError,
        ["formation.stifness", "unknown"],
    ),
    ("unknown-top", with_("formations", {}), ValueError, ["formations", "unknown"]),
    ("unknown-start", with_("start.centre", [0.0, 0.0]), ValueError, ["start.centre"]),
    ("unknown-goal", with_("goal.centre", [0.0, 0.0]), ValueError, ["goal.centre"]),
    ("unknown-controller", with_("controller.nu_gian", 3.0), ValueError, ["controller.nu_gian"]),
    (
        "unknown-obstacle",
        with_("obstacles.0", {"center": [5, 5], "radius": 1, "radios": 2}),
        ValueError,
        ["obstacles[0].radios"],
    ),
    ("unknown-sim", with_("sim.dtt", 0.1), ValueError, ["sim.dtt"]),
    (
        "unknown-link-axis",
        with_("formation.stiffness", {"x": [1] * 4, "z": [1] * 4}),
        ValueError,
        ["formation.stiffness.z"],
    ),
    (
        "obstacle-missing-radius",
        with_("obstacles.0", {"center": [5.0, 5.0]}),
        ValueError,
        ["obstacles[0].radius"],
    ),
    # modes and indices
    (
        "avoid-unknown",
        with_("controller.avoid", "leaders"),
        ValueError,
        ["controller.avoid", "leaders"],
    ),
    (
        "coleader-out-of-range",
        with_("formation.coleaders", [0, 5]),
        ValueError,
        ["formation.coleaders[1]", "5"],
    ),
    (
        "coleader-negative",
        with_("formation.coleaders", [-1]),
        ValueError,
        ["formation.coleaders[0]", "-1"],
    ),
    (
        "coleader-repeated",
        with_("formation.coleaders", [1, 1]),
        ValueError,
        ["formation.coleaders[1]", "1"],
    ),
    ("coleader-empty", with_("formation.coleaders", []), ValueError, ["formation.coleaders"]),
    (
        "coleaders-unknown-word",
        with_("formation.coleaders", "convex"),
        ValueError,
        ["formation.coleaders", "convex"],
    ),
    # starts and goals inside or on an obstacle
    (
        "start-inside",
        with_("obstacles", [{"center": [-12.0, -9.0], "radius": 0.5}]),
        ValueError,
        ["start.center", "obstacles[0]"],
    ),
    # agent 0 starts at [-13.04, -9.68]: exactly on this circle
    (
        "start-on-boundary",
        with_("obstacles", [{"center": [-12.54, -9.68], "radius": 0.5}]),
        ValueError,
        ["start.center", "agent 0", "obstacles[0]"],
    ),
    (
        "start-position-inside",
        with_(
            "obstacles", [{"center": [0.16, 0.37], "radius": 0.1}], with_("start", {"positions": P})
        ),
        ValueError,
        ["start.positions[1]", "obstacles[0]"],
    ),
    (
        "goal-inside",
        with_("obstacles", [{"center": [0.0, 0.0], "radius": 0.2}]),
        ValueError,
        ["goal.center", "obstacles[0]"],
    ),
    (
        "goal-inside-second-obstacle",
        with_(
            "obstacles",
            [{"center": [-6.0, -4.5], "radius": 1.0}, {"center": [1.06, -0.98], "radius": 0.3}],
        ),
        ValueError,
        ["goal.center", "agent 2", "obstacles[1]"],
    ),
    # wrong types
    (
        "nu-gain-string",
        with_("controller.nu_gain", "ten"),
        TypeError,
        ["controller.nu_gain", "ten"],
    ),
    ("duration-string", with_("sim.duration", "20"), TypeError, ["sim.duration", "20"]),
    ("mass-string", with_("formation.mass", "1"), TypeError, ["formation.mass"]),
    (
        "shape-element-string",
        with_("formation.shape", [[0, 0], ["a", 1]]),
        TypeError,
        ["formation.shape[1][0]", "a"],
    ),
    ("radius-string", with_("obstacles.0.radius", "1"), TypeError, ["obstacles[0].radius"]),
    ("mass-bool", with_("formation.mass", True), TypeError, ["formation.mass"]),
    ("avoid-int", with_("controller.avoid", 3), TypeError, ["controller.avoid", "3"]),
    (
        "coleader-float",
        with_("formation.coleaders", [0.5]),
        TypeError,
        ["formation.coleaders[0]", "0.5"],
    ),
    (
        "stiffness-list",
        with_("formation.stiffness", [1.0, 2.0, 3.0, 4.0]),
        TypeError,
        ["formation.stiffness"],
    ),
    (
        "obstacles-not-list",
        with_("obstacles", {"center": [5, 5], "radius": 1}),
        TypeError,
        ["obstacles"],
    ),
    ("name-int", with_("name", 3), TypeError, ["name"]),
    ("section-not-table", with_("controller", 1.0), TypeError, ["controller"]),
]


@pytest.mark.parametrize(("d", "exc", "parts"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_input(d, exc, parts):
    with pytest.raises(exc) as info:
        Scenario.from_dict(d)
    msg = str(info.value)
    assert type(info.value) is exc, f"{type(info.value).__name__}: {msg}"
    for p in parts:
        assert p in msg, f"{p!r} not in {msg!r}"
    # the key comes first in the message, the way users read it
    assert msg.startswith(parts[0].split("[")[0]), msg


def test_not_a_dict():
    with pytest.raises(TypeError, match="scenario"):
        Scenario.from_dict([1, 2])  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("text", "key"),
    [
        (
            "[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\nstifness = 5500.0\n",
            "formation.stifness",
        ),
        (
            "[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\n[sim]\ndurration = 3.0\n",
            "sim.durration",
        ),
        ("naem = 'x'\n[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\n", "naem"),
        ("[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\nmass = nan\n", "formation.mass"),
        (
            "[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\n[[obstacles]]\ncenter = [5.0, 5.0]\nradius = inf\n",
            "obstacles[0].radius",
        ),
        (
            "[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\n[controller]\navoid = 'sometimes'\n",
            "controller.avoid",
        ),
    ],
)
def test_bad_toml_file(tmp_path, text, key):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError) as info:
        Scenario.load(p)
    assert key in str(info.value)
    assert str(p) in str(info.value)  # the file is named too


def test_bad_json_file(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"formation": {"shape": [[0, 0], [1, 1]], "damping": -3.0}}))
    with pytest.raises(ValueError, match=r"formation\.damping.*-3"):
        Scenario.load(p)


def test_syntax_errors_are_value_errors(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[formation\nshape = ")
    with pytest.raises(ValueError):
        Scenario.load(p)
    q = tmp_path / "broken.json"
    q.write_text("{not json")
    with pytest.raises(ValueError):
        Scenario.load(q)
    y = tmp_path / "x.yaml"
    y.write_text("formation: {}")
    with pytest.raises(ValueError, match="unknown format"):
        Scenario.load(y)


def test_simulate_overrides_are_checked():
    s = Scenario.from_dict(base())
    with pytest.raises(ValueError, match="dt"):
        simulate(s, dt=-0.1)
    with pytest.raises(ValueError, match="duration"):
        simulate(s, duration=NAN)
    with pytest.raises(TypeError, match="duration"):
        simulate(s, duration="5")  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- shared abscissa


def test_shared_abscissa_and_ordinate_simulate():
    """Two agents with the same desired x (and two with the same y) are accepted: the chain
    on that axis gets a link of rest length 0, and the formation still converges."""
    shape = [[0.0, 0.0], [0.0, 1.0], [1.0, 0.5], [2.0, 0.5], [1.0, 1.5]]
    d = {
        "formation": {"shape": shape},
        "start": {
            "positions": [[-3.3, -2.2], [-2.9, -1.1], [-2.1, -1.4], [-1.0, -1.6], [-2.0, -0.4]],
        },
        "sim": {"duration": 20.0},
    }
    s = Scenario.from_dict(d)
    sx, sy = s.chain_orders
    # the tied agents are adjacent in chain order, ties broken by index
    assert list(sx) == [0, 1, 2, 4, 3]
    assert list(sy) == [0, 2, 3, 1, 4]
    r = simulate(s)
    assert np.all(np.isfinite(r.positions))
    assert r.metrics["final_goal_error"] < 0.05
    q = r.positions[-1]
    assert abs(q[0, 0] - q[1, 0]) < 0.05  # same abscissa at rest
    assert abs(q[2, 1] - q[3, 1]) < 0.05  # same ordinate at rest
    assert math.isfinite(r.metrics["min_pair_distance"]) and r.metrics["min_pair_distance"] > 0.3


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ('{"name": "a", "name": "b", "formation": {"shape": [[0, 0], [1, 1]]}}', '"name"'),
        ('{"formation": {"shape": [[0, 0], [1, 1]], "mass": 1.0, "mass": 2.0}}', '"mass"'),
        (
            '{"formation": {"shape": [[0, 0], [1, 1]]}, "formation": {"shape": [[0, 0]]}}',
            '"formation"',
        ),
    ],
)
def test_json_duplicate_keys_are_refused_naming_the_key(tmp_path, text, key):
    # as TOML refuses them, rather than the last one silently winning
    with pytest.raises(ValueError, match=f"duplicate key {key}"):
        Scenario.from_text(text, "json")
    p = tmp_path / "dup.json"
    p.write_text(text)
    with pytest.raises(ValueError, match=f"duplicate key {key}"):
        Scenario.load(p)
    t = tmp_path / "dup.toml"
    t.write_text("[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\nmass = 1.0\nmass = 2.0\n")
    with pytest.raises(ValueError):
        Scenario.load(t)


def test_a_byte_order_mark_is_skipped_in_json_as_in_toml(tmp_path):
    s = Scenario.from_dict(base())
    for fmt in ("toml", "json"):
        p = tmp_path / f"bom.{fmt}"
        p.write_bytes(b"\xef\xbb\xbf" + s.to_text(fmt).encode())
        assert Scenario.load(p) == s, fmt
        assert Scenario.from_text("\ufeff" + s.to_text(fmt), fmt) == s, fmt


def test_random_takes_numpy_integer_seeds():
    for seed in (np.int64(5), np.uint64(5), np.int32(5)):
        assert Scenario.random(seed) == Scenario.random(5)
    assert Scenario.random(np.uint64(2**64 - 1)) == Scenario.random(2**64 - 1)
    for bad in (-1, 2**64, 1.0, True, "5"):
        with pytest.raises(ValueError, match="seed"):
            Scenario.random(bad)


def test_interpolate_refuses_times_outside_the_rollout():
    s = Scenario.from_dict(with_("sim", {"duration": 1.0, "dt": 0.05}))
    r = simulate(s, dense=True)
    end = float(r.dense_t[-1])
    assert end == pytest.approx(1.0)
    inside = np.array([0.0, 0.37, end])
    assert np.allclose(r.interpolate(inside)[[0, 2]], r.positions[[0, -1]], rtol=0, atol=1e-12)
    # a time grid's rounding past T is T
    grid = np.arange(100_001) * 1e-5
    assert grid[-1] >= end
    assert np.isfinite(r.interpolate(grid)).all()
    for bad in (1e6, end + 1e-6, -1e-9, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="times: must lie within the rollout") as info:
            r.interpolate(np.array([0.5, bad]))
        assert str(info.value).endswith(f"got {bad!r}"), info.value


def test_dt_has_a_lower_bound_the_integrator_can_step():
    # a subnormal dt used to load and then fail inside the integrator (a NaN error norm
    # blamed on sim.rtol); now the file is refused naming sim.dt and its bound
    for dt in (5e-324, 1e-300, 9e-13):
        with pytest.raises(ValueError, match=r"sim\.dt: must be within \[1e-12, 1\] s"):
            Scenario.from_dict(with_("sim", {"dt": dt, "duration": 10 * dt}))
    s = Scenario.from_dict(with_("sim", {"dt": 1e-12, "duration": 1e-11}))
    r = simulate(s)
    assert len(r.t) == 11 and np.isfinite(r.positions).all()
