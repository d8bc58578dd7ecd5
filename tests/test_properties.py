"""Property-based tests (hypothesis): scenario dicts, valid and mutated; env keyword
arguments; actions of every dtype, shape, stride and value. The contract each time: a
clean ``ValueError``/``TypeError`` (``MemoryError`` for a request beyond the machine) whose
message names the key or argument, or a result with finite numbers. Examples per test are
bounded so the whole file takes well under a minute."""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from fvsa_env import Scenario, presets, simulate
from fvsa_env.envs.single import FVSAEnv

SETTINGS = settings(
    max_examples=100,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

# ------------------------------------------------------------------------------ values

coord = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)
positive = st.floats(0.05, 20.0, allow_nan=False, allow_infinity=False)
nasty_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, -1.0, 1e-308, 5e-324, 1e6, 1e6 + 1, 1e154, 1e308, -1e308]),
    st.integers(-(2**70), 2**70),
)
nasty = st.one_of(
    nasty_numbers,
    st.none(),
    st.booleans(),
    st.text(max_size=5),
    st.lists(nasty_numbers, max_size=3),
    st.dictionaries(st.text(max_size=3), nasty_numbers, max_size=2),
)


@st.composite
def shapes(draw, min_n=2, max_n=8):
    n = draw(st.integers(min_n, max_n))
    # distinct points on a jittered grid (so the duplicate check does not reject them)
    pts = draw(
        st.lists(
            st.tuples(st.integers(-6, 6), st.integers(-6, 6)), min_size=n, max_size=n, unique=True
        )
    )
    jit = draw(st.floats(0.0, 0.4))
    return [[x + jit * ((i * 7) % 3) / 3, y + 0.5 * jit] for i, (x, y) in enumerate(pts)]


@st.composite
def scenario_dicts(draw):
    shape = draw(shapes())
    n = len(shape)
    d: dict = {"formation": {"shape": shape}}
    if draw(st.booleans()):
        d["formation"]["mass"] = draw(
            st.one_of(positive, st.lists(positive, min_size=n, max_size=n))
        )
    if draw(st.booleans()):
        d["formation"]["stiffness"] = draw(st.floats(10.0, 1e5))
    if draw(st.booleans()):
        d["formation"]["damping"] = draw(st.floats(10.0, 1e5))
    d["start"] = {"center": [draw(st.floats(-200, -100)), draw(coord)]}
    if draw(st.booleans()):
        d["start"]["velocities"] = [[draw(st.floats(-3, 3)), 0.0] for _ in range(n)]
    d["goal"] = {"center": [draw(st.floats(100, 200)), draw(coord)]}
    d["controller"] = {
        "alpha": draw(positive),
        "b": draw(positive),
        "nu_gain": draw(st.floats(0.0, 30.0)),
        "avoid": draw(st.sampled_from(["coleaders", "all", "none"])),
    }
    k = draw(st.integers(0, 3))
    d["obstacles"] = [
        {"center": [draw(st.floats(-40, 40)), draw(coord)], "radius": draw(st.floats(0.1, 3.0))}
        for _ in range(k)
    ]
    d["sim"] = {"duration": draw(st.floats(0.1, 0.5)), "dt": draw(st.sampled_from([0.01, 0.05]))}
    if draw(st.booleans()):
        d["name"] = draw(st.text(max_size=20))
    return d


def _paths(d, prefix=""):
    """Every (path, container, key) of a nested dict/list."""
    out = []
    items = d.items() if isinstance(d, dict) else enumerate(d)
    for k, v in items:
        if isinstance(d, dict):
            p = f"{prefix}.{k}" if prefix else str(k)
        else:
            p = f"{prefix}[{k}]"
        out.append((p, d, k))
        if isinstance(v, (dict, list)):
            out.extend(_paths(v, p))
    return out


KEY_AT_START = re.compile(
    r"^(scenario|name|formation|start|goal|controller|obstacles|sim)([.\[:]|$)"
)


def _finite_rollout(r):
    assert np.isfinite(r.positions).all() and np.isfinite(r.velocities).all()
    assert np.isfinite(r.controls).all()
    for k, v in r.metrics.items():
        if isinstance(v, float) and k not in (
            "min_obstacle_clearance",
            "min_clearance_coleaders",
            "min_clearance_interior",
            "time_to_converge",
        ):
            assert math.isfinite(v), (k, v)


# ------------------------------------------------------------------------------ scenarios


@SETTINGS
@given(scenario_dicts())
def test_valid_scenarios_round_trip_and_simulate_finitely(d):
    try:
        s = Scenario.from_dict(d)
    except ValueError as e:  # a random obstacle may cover a start or goal: named, clean
        assert "obstacles[" in str(e) and KEY_AT_START.match(str(e)), str(e)
        return
    assert Scenario.from_dict(s.to_dict()) == s
    assert Scenario.from_text(s.to_text("json"), "json") == s
    assert Scenario.from_text(s.to_text("toml"), "toml") == s
    _finite_rollout(simulate(s))


@SETTINGS
@given(scenario_dicts(), st.data())
def test_mutated_scenarios_fail_cleanly_or_simulate_finitely(d, data):
    paths = _paths(d)
    path, container, key = data.draw(st.sampled_from(paths), label="mutated")
    container[key] = data.draw(nasty, label="value")
    try:
        s = Scenario.from_dict(d)
    except (ValueError, TypeError) as e:
        msg = str(e)
        assert KEY_AT_START.match(msg), msg
        assert "\n" not in msg
        return
    _finite_rollout(simulate(s))


@settings(max_examples=80, deadline=None)
@given(st.text(max_size=200), st.sampled_from(["toml", "json"]))
def test_arbitrary_text_never_crashes_the_parser(text, fmt):
    try:
        Scenario.from_text(text, fmt)
    except (ValueError, TypeError) as e:
        assert str(e)


# ------------------------------------------------------------------------------ env kwargs

env_kwargs = st.fixed_dictionaries(
    {},
    optional={
        # every preset, and one name that is none
        "formation": st.sampled_from([*presets.FORMATIONS, "hexagon"]),
        "n_agents": st.one_of(st.integers(-3, 12), st.sampled_from([2**31, 2**64, 10**6])),
        "formation_size": st.one_of(st.floats(0.3, 3.0), nasty_numbers),
        "field": st.one_of(
            st.sampled_from([*presets.FIELDS, "nope"]),
            st.fixed_dictionaries(
                {"preset": st.sampled_from(["sparse", "gap"])},
                optional={
                    "heading": st.lists(nasty_numbers, min_size=2, max_size=2),
                    "lateral": nasty_numbers,
                    "gap_factor": st.lists(nasty_numbers, min_size=2, max_size=2),
                    "n_obstacles": st.one_of(st.integers(-2, 6), nasty_numbers),
                    "radius": st.lists(st.floats(0.1, 2.0), min_size=2, max_size=2),
                },
            ),
        ),
        "action_mode": st.sampled_from(["nu", "accel", "other"]),
        "residual_scale": st.one_of(st.floats(0.0, 50.0), nasty_numbers),
        "dt": st.one_of(st.sampled_from([0.01, 0.05, 0.1]), nasty_numbers),
        "nu_gain": st.one_of(st.floats(0.0, 30.0), nasty_numbers),
        "k_obstacles": st.integers(-1, 70),
        "goal_tolerance": st.one_of(st.floats(0.01, 1.0), nasty_numbers),
    },
)

KWARG_AT_START = re.compile(
    r"^(formation|n_agents|formation_size|field|action_mode|residual_scale|dt|nu_gain|"
    r"k_obstacles|goal_tolerance|controller|slots)([.\[:]|$| )"
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(env_kwargs, st.integers(0, 2**32))
def test_env_kwargs_fail_cleanly_or_step_finitely(kwargs, seed):
    try:
        env = FVSAEnv(**kwargs)
        obs, _ = env.reset(seed=seed)
    except (ValueError, TypeError, MemoryError) as e:
        msg = str(e)
        assert KWARG_AT_START.match(msg), msg
        return
    assert np.isfinite(obs).all()
    rng = np.random.default_rng(seed)
    for _ in range(3):
        try:
            obs, r, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        except ValueError as e:  # the engine may refuse a step it cannot integrate
            assert "step" in str(e), str(e)
            return
        assert np.isfinite(obs).all() and math.isfinite(r)


# ------------------------------------------------------------------------------ actions

_ENVS: dict[str, FVSAEnv] = {}


def _env(mode: str) -> FVSAEnv:
    if mode not in _ENVS:
        e = FVSAEnv(action_mode=mode, field="dense")
        e.reset(seed=1)
        _ENVS[mode] = e
    return copy.deepcopy(_ENVS[mode])


action_dtypes = st.sampled_from([np.float16, np.float32, np.float64, np.longdouble, np.int32])


@st.composite
def actions(draw, n):
    dtype = draw(action_dtypes)
    length = draw(st.sampled_from([n, n, n, n - 1, n + 1, 1]))
    step = draw(st.sampled_from([1, 2, 3, -1]))
    width = {np.float16: 16, np.float32: 32}.get(dtype, 64)
    elements = (
        st.integers(-5, 5)
        if dtype is np.int32
        else st.floats(allow_nan=True, allow_infinity=True, width=width)
    )
    base = draw(hnp.arrays(dtype, abs(step) * length, elements=elements))
    a = base[::step] if step > 0 else base[::-1]
    if step == -1:
        a = a[:length]
    if draw(st.booleans()) and a.size:
        a = a.reshape(1, -1)
    return a


@pytest.mark.parametrize("mode", ["nu", "accel"])
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_actions_of_any_dtype_shape_and_stride(mode, data):
    env = _env(mode)
    n = env.action_space.shape[0]
    a = data.draw(actions(n))
    ref = _env(mode)
    try:
        out = env.step(a)
    except ValueError as e:
        msg = str(e)
        flat = np.asarray(a, dtype=np.float64).reshape(-1) if np.asarray(a).size else np.zeros(0)
        if msg.startswith("action: expected shape"):
            assert np.asarray(a).shape != (n,)
        else:
            m = re.match(r"^action\[(\d+)\]: must be finite", msg)
            assert m, msg
            assert not np.isfinite(flat[int(m.group(1))])
        return
    a64 = np.asarray(a, dtype=np.float64).reshape(n)
    assume(np.isfinite(a64).all())
    want = ref.step(np.clip(a64, -1, 1).astype(np.float32))
    np.testing.assert_array_equal(out[0], want[0])
    assert out[1] == want[1]
    assert np.isfinite(out[0]).all() and math.isfinite(out[1])


# ------------------------------------------------------------------------------ scales


@st.composite
def shapes_at_any_scale(draw):
    """Shapes of 2 … 3000 agents at every scale, spacing and place: lattices, clusters and
    lines, spacing 1e-9 m … 1e4 m, anywhere within the coordinates' bound."""
    n = draw(st.integers(2, 3000))
    kind = draw(st.sampled_from(["grid", "line", "cluster", "two clusters"]))
    spacing = 10.0 ** draw(st.floats(-8.9, 4.0))
    rng = np.random.default_rng(draw(st.integers(0, 2**32)))
    if kind == "grid":
        w = int(np.ceil(np.sqrt(n)))
        pts = np.stack([np.arange(n) % w, np.arange(n) // w], 1) * spacing
    elif kind == "line":
        pts = np.stack([np.arange(n) * spacing, np.zeros(n)], 1)
    else:
        pts = rng.uniform(0, spacing * np.sqrt(n), (n, 2))
        if kind == "two clusters":
            pts[n // 2 :] += 1e3 * spacing
    extent = np.abs(pts).max()
    room = max(0.0, 1e6 - extent)
    off = np.array([draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0))]) * room * 0.5
    return (pts + off).tolist()


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shapes_at_any_scale(), st.sampled_from([0.0, 1e-6, 0.1, 1.0]))
def test_shapes_at_every_scale_are_refused_at_once_or_simulate_quickly(shape, cd):
    import time

    d = {"formation": {"shape": shape}, "sim": {"duration": 0.1, "contact_distance": cd}}
    t = time.perf_counter()
    try:
        s = Scenario.from_dict(d)
    except ValueError as e:  # points closer than 1e-9 m, or packed within the contact distance
        msg = str(e)
        assert msg.startswith("formation.shape") or msg.startswith("start."), msg
        assert time.perf_counter() - t < 2.0
        return
    r = simulate(s)
    _finite_rollout(r)
    assert time.perf_counter() - t < 20.0, (len(shape), time.perf_counter() - t)


# ------------------------------------------------------------------------------ threads

thread_ops = st.lists(
    st.sampled_from(["step", "reset", "pickle", "deepcopy", "positions", "metrics", "scenario"]),
    min_size=1,
    max_size=12,
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(thread_ops, min_size=2, max_size=4), st.booleans())
def test_threads_stepping_pickling_and_reading_one_env(programs, vector):
    """Threads run random calls on one env at once: each call succeeds or is the
    RuntimeError naming the busy class, never a panic or a wrong state; afterwards the env
    steps on as before."""
    import pickle
    import threading

    from fvsa_env.envs.vector import FVSAVectorEnv

    env = FVSAVectorEnv(num_envs=3, threads=2) if vector else FVSAEnv(field="dense")
    env.reset(seed=3)
    shape = env.action_space.shape
    errors: list[BaseException] = []

    def call(op):
        a = np.zeros(shape, np.float32)
        if op == "step":
            out = env.step(a)
            assert np.isfinite(out[0]).all()
        elif op == "reset":
            env.reset(seed=5)
        elif op == "pickle":
            pickle.loads(pickle.dumps(env))
        elif op == "deepcopy":
            copy.deepcopy(env)
        elif op == "positions":
            p = env.positions(0) if vector else env.positions
            assert np.isfinite(p).all()
        elif op == "metrics":
            env.reward_terms() if vector else env.metrics()
        else:
            env.scenario(0) if vector else env.scenario

    def run(program):
        for op in program:
            try:
                call(op)
            except RuntimeError as e:
                if "in use by another thread" not in str(e):
                    errors.append(e)
            except BaseException as e:  # noqa: BLE001 - reported below
                errors.append(e)

    threads = [threading.Thread(target=run, args=(p,)) for p in programs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not any(t.is_alive() for t in threads), "a thread hangs"
    assert not errors, errors
    out = env.step(np.zeros(shape, np.float32))
    assert np.isfinite(out[0]).all()
