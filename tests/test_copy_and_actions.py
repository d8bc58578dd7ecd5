"""Copying and pickling every env mid-episode continues the episode exactly; actions of any
stride and real dtype are accepted, finite out-of-range values clipped, non-finite ones
rejected by index, and a bad batch action changes nothing."""

from __future__ import annotations

import copy
import pickle
import threading

import gymnasium as gym
import numpy as np
import pytest

import fvsa_env
from fvsa_env.envs.single import FVSAEnv
from fvsa_env.envs.vector import FVSAVectorEnv
from fvsa_env.sb3 import SB3VecEnv

COPIES = {
    "deepcopy": copy.deepcopy,
    "pickle": lambda obj: pickle.loads(pickle.dumps(obj)),
}


def _same(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    else:
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("kwargs", [{}, {"action_mode": "accel", "field": "dense"}])
def test_single_env_copy_continues_exactly(kwargs):
    env = gym.make("FVSA-v0", **kwargs)
    rng = np.random.default_rng(0)
    env.reset(seed=11)
    for _ in range(40):
        env.step(env.action_space.sample() * 0 + rng.uniform(-1, 1, env.action_space.shape))
    for how, make in COPIES.items():
        ref, c = env, make(env)
        acts = rng.uniform(-1, 1, (60, *env.action_space.shape)).astype(np.float32)
        for a in acts:
            _same(ref.step(a), c.step(a))
        # and the episodes after: seeds continue in the same stream
        _same(ref.reset(), c.reset())
        _same(ref.step(acts[0]), c.step(acts[0]))
        assert ref.unwrapped.scenario == c.unwrapped.scenario, how


def test_fresh_and_unseeded_envs_copy_exactly():
    env = FVSAEnv()
    c = pickle.loads(pickle.dumps(env))
    a = np.zeros(env.action_space.shape, np.float32)
    _same(env.step(a), c.step(a))
    env.reset()  # a draw from np_random, then the stream
    for _ in range(3):
        env.reset()
    env.step(a)
    c = pickle.loads(pickle.dumps(env))
    _same(env.step(a), c.step(a))
    _same(env.reset(), c.reset())


def test_copy_is_independent():
    env = FVSAEnv()
    env.reset(seed=2)
    c = copy.deepcopy(env)
    before = env.positions.copy()
    for _ in range(5):
        c.step(np.ones(env.action_space.shape, np.float32))
    np.testing.assert_array_equal(env.positions, before)


def test_vector_env_copy_continues_exactly_across_autoresets():
    v = FVSAVectorEnv(num_envs=4, max_episode_steps=25, field="sparse")
    rng = np.random.default_rng(1)
    v.reset(seed=7)
    for _ in range(40):  # past one autoreset of every sub-env
        v.step(rng.uniform(-1, 1, v.action_space.shape))
    for make in COPIES.values():
        ref, c = v, make(v)
        for _ in range(40):
            a = rng.uniform(-1, 1, v.action_space.shape)
            _same(ref.step(a), c.step(a))


@pytest.mark.parametrize("shared", [False, True])
def test_sb3_vecenv_copy_continues_exactly(shared):
    v = SB3VecEnv(num_envs=3, shared=shared, max_episode_steps=20, seed=5)
    rng = np.random.default_rng(2)
    v.reset()
    for _ in range(30):
        v.step(rng.uniform(-1, 1, (v.num_envs, *v.action_space.shape)))
    for make in COPIES.values():
        ref, c = v, make(v)
        for _ in range(30):
            a = rng.uniform(-1, 1, (v.num_envs, *v.action_space.shape))
            o1, r1, d1, i1 = ref.step(a)
            o2, r2, d2, i2 = c.step(a)
            _same((o1, r1, d1), (o2, r2, d2))
            for info in (*i1, *i2):  # the episode's wall-clock time differs, of course
                info.get("episode", {}).pop("t", None)
            _same(i1, i2)


def test_pettingzoo_copy_continues_exactly():
    env = fvsa_env.parallel_env(field="medium")
    rng = np.random.default_rng(3)
    env.reset(seed=4)

    def acts():
        return {a: rng.uniform(-1, 1, env.action_space(a).shape) for a in env.agents}

    for _ in range(30):
        env.step(acts())
    for make in COPIES.values():
        ref, c = env, make(env)
        for _ in range(30):
            a = acts()
            _same(ref.step(a), c.step(a))
        _same(ref.state(), c.state())


def test_vector_reset_info_carries_episode_seeds():
    v = FVSAVectorEnv(num_envs=3)
    _, info = v.reset(seed=40)
    np.testing.assert_array_equal(info["episode_seed"], [40, 41, 42])
    assert info["_episode_seed"].all()
    single = FVSAEnv()
    _, sinfo = single.reset(seed=41)
    assert sinfo["episode_seed"] == info["episode_seed"][1]
    _, info = v.reset()
    assert all(int(s) >= 2**62 for s in info["episode_seed"])
    assert [v.scenario(i) for i in range(3)] == [
        fvsa_env.Scenario(v._core.scenario(i)) for i in range(3)
    ]


# ------------------------------------------------------------------------------ actions


def test_any_stride_and_real_dtype_gives_the_same_step():
    env = FVSAEnv(field="dense")
    n = env.action_space.shape[0]
    base = np.linspace(-0.9, 0.9, n)
    env.reset(seed=0)
    ref = copy.deepcopy(env).step(base.astype(np.float32))
    strided = np.zeros(2 * n, np.float32)
    strided[::2] = base
    reversed_ = np.ascontiguousarray(base[::-1].astype(np.float32))[::-1]
    for a in (
        strided[::2],
        reversed_,
        base.astype(np.float64),
        base.astype(np.longdouble),
        list(base.astype(np.float32)),
    ):
        _same(copy.deepcopy(env).step(a), ref)
    out = copy.deepcopy(env).step(base.astype(np.float16))
    assert np.isfinite(out[0]).all()
    assert (
        copy.deepcopy(env).step(np.zeros(n, dtype=np.int64))[1]
        == copy.deepcopy(env).step(np.zeros(n, np.float32))[1]
    )


def test_finite_out_of_range_actions_are_clipped():
    env = FVSAEnv()
    env.reset(seed=0)
    n = env.action_space.shape[0]
    ones = copy.deepcopy(env).step(np.ones(n, np.float32))
    for big in (1e300, 1e38, 5.0, np.longdouble("1e4000")):
        _same(copy.deepcopy(env).step(np.full(n, big)), ones)
    _same(copy.deepcopy(env).step(np.full(n, -1e300)), copy.deepcopy(env).step(-np.ones(n)))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_name_the_index(bad):
    env = FVSAEnv(action_mode="accel")
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float64)
    a[3] = bad
    with pytest.raises(ValueError, match=r"^action\[3\]: must be finite"):
        env.step(a)
    v = FVSAVectorEnv(num_envs=3)
    v.reset(seed=0)
    a = np.zeros(v.action_space.shape)
    a[2, 1] = bad
    with pytest.raises(ValueError, match=r"^actions\[2, 1\]: must be finite"):
        v.step(a)


@pytest.mark.parametrize("bad", [None, "0.5", {"a": 1}, np.array(["x"]), np.array([1 + 1j])])
def test_non_numeric_actions_are_type_errors(bad):
    env = FVSAEnv()
    env.reset(seed=0)
    with pytest.raises(TypeError):
        env.step(bad)


def test_a_bad_batch_action_changes_nothing():
    v = FVSAVectorEnv(num_envs=4, max_episode_steps=30)
    rng = np.random.default_rng(5)
    v.reset(seed=9)
    for _ in range(10):
        v.step(rng.uniform(-1, 1, v.action_space.shape))
    untouched = copy.deepcopy(v)
    a = rng.uniform(-1, 1, v.action_space.shape)
    a[3, 0] = np.nan
    with pytest.raises(ValueError, match=r"actions\[3, 0\]"):
        v.step(a)
    for i in range(4):
        np.testing.assert_array_equal(v.positions(i), untouched.positions(i))
    for _ in range(30):  # still usable, and identical to the batch that never saw it
        a = rng.uniform(-1, 1, v.action_space.shape)
        _same(v.step(a), untouched.step(a))
    sb = SB3VecEnv(num_envs=2, seed=0)
    sb.reset()
    with pytest.raises(ValueError, match=r"actions\[1, 0\]"):
        bad = np.zeros((2, *sb.action_space.shape))
        bad[1, 0] = np.inf
        sb.step(bad)


def test_pettingzoo_action_checks():
    env = fvsa_env.parallel_env(action_mode="accel")
    env.reset(seed=0)
    agent = env.agents[0]
    rest = {a: np.zeros(2, np.float32) for a in env.agents}  # every agent needs an action
    for bad in ([0.1, 0.2], None, "x"):
        with pytest.raises(TypeError, match="actions"):
            env.step(bad)
    with pytest.raises(TypeError, match=f"actions\\[{agent!r}\\]"):
        env.step({**rest, agent: None})
    with pytest.raises(ValueError, match=f"actions\\[{agent!r}\\]: expected shape \\(2,\\)"):
        env.step({**rest, agent: np.array([0.5])})  # width 1 in accel mode: not broadcast
    with pytest.raises(ValueError, match=f"actions\\[{agent!r}\\]: expected shape"):
        env.step({**rest, agent: np.zeros(3)})
    with pytest.raises(ValueError, match=f"actions\\[{agent!r}\\]\\[1\\]: must be finite"):
        env.step({**rest, agent: np.array([0.0, np.nan])})
    obs, *_ = env.step({**rest, agent: np.array([1e300, -1e300])})  # clipped
    assert all(np.isfinite(o).all() for o in obs.values())


def _busy_calls(core):
    """Every way to reach a core batch from Python: pickling, copying and its accessors."""
    i = 0
    return {
        "pickle": lambda: pickle.dumps(core),
        "copy": lambda: copy.copy(core),
        "deepcopy": lambda: copy.deepcopy(core),
        "len": lambda: len(core),
        "obs_dim": lambda: core.obs_dim,
        "simd": lambda: core.simd,
        "episode_seeds": lambda: core.episode_seeds(),
        "scenario": lambda: core.scenario(i),
        "positions": lambda: core.positions(i),
        "metrics_all": lambda: core.metrics_all(),
        "reset": lambda: core.reset(None),
    }


def test_a_batch_busy_on_another_thread_is_a_runtime_error_naming_it():
    # A step releases the GIL while it runs: another thread's call on the same batch finds
    # it in use. That is a RuntimeError naming the class (not a PanicException, which
    # `except Exception` does not catch), and the object stays usable afterwards.
    env = FVSAVectorEnv(num_envs=8, formation="grid", field="dense", threads=1)
    env.reset(seed=0)
    core = env._core
    acts = np.zeros(env._act_shape, np.float32)
    stop = threading.Event()
    errors: list[BaseException] = []

    def stepper():
        try:
            while not stop.is_set():
                try:
                    core.step(acts)
                except RuntimeError as e:  # the main thread's reset holds it
                    assert "CoreBatch: in use by another thread" in str(e), e
        except BaseException as e:  # noqa: BLE001 - the test reports whatever escaped
            errors.append(e)

    t = threading.Thread(target=stepper)
    t.start()
    busy: dict[str, int] = dict.fromkeys(_busy_calls(core), 0)
    try:
        for _ in range(200_000):
            for name, call in _busy_calls(core).items():
                try:
                    call()
                except RuntimeError as e:
                    assert "CoreBatch: in use by another thread" in str(e), (name, e)
                    busy[name] += 1
            if all(busy.values()):
                break
    finally:
        stop.set()
        t.join()
    assert not errors, errors
    assert all(busy.values()), busy
    # usable once the other thread is done
    c = pickle.loads(pickle.dumps(core))
    np.testing.assert_array_equal(c.step(acts)["obs"], core.step(acts)["obs"])


def test_a_long_single_env_step_lets_other_threads_run_and_refuses_a_second_call():
    # two agents at max_substep = dt / 2e5: one control step takes about a second, the GIL
    # released meanwhile
    s = fvsa_env.Scenario.from_dict(
        {
            "formation": {"shape": [[0, 0], [1, 0]]},
            "sim": {"duration": 1.0, "dt": 0.05, "max_substep": 0.05 / 2e5},
        }
    )
    env = FVSAEnv(scenario=s)
    env.reset(seed=0)
    core = env._core
    a = np.zeros(env._act_shape, np.float32)
    ticks = 0
    refused: list[str] = []
    running = threading.Event()

    def other():
        nonlocal ticks
        running.wait(10)
        while running.is_set():
            ticks += 1
            try:
                core.step(a)
            except RuntimeError as e:
                refused.append(str(e))
            threading.Event().wait(0.005)

    t = threading.Thread(target=other)
    t.start()
    try:
        running.set()
        core.step(a)
    finally:
        running.clear()
        t.join(10)
    assert ticks >= 5, ticks
    assert refused and all("in use by another thread" in m for m in refused), refused[:3]
