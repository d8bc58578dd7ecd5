"""The PettingZoo env (``fvsa_env.parallel_env`` / ``fvsa_env.env``).

PettingZoo's own checkers, agent naming, per-agent spaces as slices of the single env,
multi-step determinism (``parallel_seed_test`` only compares the first step), the team
reward, ``state()``, truncation and bad input.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    state_test,
)

import fvsa_env
from fvsa_env.envs.single import FVSAEnv

CONFIGS = {
    "pentagon-nu": {"field": "sparse"},
    "grid9-accel": {"field": "sparse", "formation": "grid", "n_agents": 9, "action_mode": "accel"},
    "random6-nu": {"field": "sparse", "formation": "random", "n_agents": 6},
}
CONFIG_IDS = list(CONFIGS)


def _actions(env, rng):
    return {a: rng.uniform(-1, 1, env.action_space(a).shape).astype(np.float32) for a in env.agents}


# ---------------------------------------------------------------------------------------
# PettingZoo's checkers
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", CONFIG_IDS)
def test_parallel_api_test(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the fixed agent set: no warning for any formation
        parallel_api_test(fvsa_env.parallel_env(max_cycles=80, **CONFIGS[name]), num_cycles=200)


@pytest.mark.parametrize("name", CONFIG_IDS)
def test_parallel_seed_test(name):
    parallel_seed_test(lambda: fvsa_env.parallel_env(**CONFIGS[name]))


def test_max_cycles_test():
    max_cycles_test(fvsa_env)


@pytest.mark.parametrize("name", ["pentagon-nu", "grid9-accel"])
def test_aec_api_test(name):
    api_test(fvsa_env.env(max_cycles=50, **CONFIGS[name]), num_cycles=120)


def test_render_test(monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")

    def env_fn(render_mode=None):
        return fvsa_env.env(field="sparse", max_cycles=20, render_mode=render_mode)

    render_test(env_fn)


@pytest.mark.parametrize("name", CONFIG_IDS)
def test_state_test(name):
    state_test(fvsa_env.env(**CONFIGS[name]), fvsa_env.parallel_env(**CONFIGS[name]))


def test_metadata():
    env = fvsa_env.parallel_env(field="sparse")
    assert env.metadata["name"] == "fvsa_v0"
    assert set(env.metadata["render_modes"]) >= {"rgb_array", "human"}


# ---------------------------------------------------------------------------------------
# Agents and spaces
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kw", "expected"),
    [
        ({"field": "sparse"}, [0, 1, 2, 3, 4]),
        ({"field": "sparse", "formation": "grid", "n_agents": 9}, [0, 1, 2, 3, 5, 6, 7, 8]),
        ({"field": "sparse", "formation": "line", "n_agents": 3}, [0, 1, 2]),
    ],
)
def test_agents_are_the_coleaders_by_index(kw, expected):
    env = fvsa_env.parallel_env(**kw)
    env.reset(seed=0)
    names = [f"coleader_{i}" for i in expected]
    assert env.possible_agents == names
    assert env.agents == names
    assert env.unwrapped_env.scenario.coleaders.tolist() == expected


def test_random_formation_keeps_every_robot_as_an_agent_and_masks_the_inactive():
    env = fvsa_env.parallel_env(field="sparse", formation="random", n_agents=6)
    possible = [f"coleader_{i}" for i in range(6)]
    assert env.possible_agents == possible
    seen = set()
    single = env.unwrapped_env
    per = single.obs_per_slot
    ref = FVSAEnv(field="sparse", formation="random", n_agents=6)
    for seed in range(40):
        obs, infos = env.reset(seed=seed)
        ref_obs, _ = ref.reset(seed=seed)
        co = single.scenario.coleaders.tolist()
        assert env.agents == possible and env.possible_agents == possible
        assert env.active_agents == [f"coleader_{i}" for i in co]
        seen.add(len(co))
        for a in possible:
            i = int(a.split("_")[1])
            assert infos[a]["active"] is (i in co)
            if i in co:
                s = single.slot_agents.index(i)
                assert obs[a][7] == 1.0
                np.testing.assert_array_equal(obs[a], ref_obs[s * per : (s + 1) * per])
            else:
                np.testing.assert_array_equal(obs[a], np.zeros(per, np.float32))
        # an inactive agent's action changes nothing
        inactive = [a for a in possible if a not in env.active_agents]
        if inactive:
            twin = fvsa_env.parallel_env(field="sparse", formation="random", n_agents=6)
            twin.reset(seed=seed)
            env.reset(seed=seed)
            acts = {a: np.array([0.3], np.float32) for a in env.active_agents}
            o1, r1, *_ = env.step({**acts, **{a: np.array([1.0], np.float32) for a in inactive}})
            o2, r2, *_ = twin.step(acts)
            assert r1 == r2 and all(np.array_equal(o1[a], o2[a]) for a in possible)
    assert len(seen) > 1, "random formations should have varying numbers of co-leaders"


@pytest.mark.parametrize("name", CONFIG_IDS)
def test_per_agent_spaces_are_slices_of_the_single_env(name):
    kw = CONFIGS[name]
    par = fvsa_env.parallel_env(**kw)
    single = FVSAEnv(**kw)
    per, w = single.obs_per_slot, single.act_per_slot
    for agent in par.possible_agents:
        osp, asp = par.observation_space(agent), par.action_space(agent)
        assert isinstance(osp, spaces.Box) and osp.dtype == np.float32
        assert osp.shape == (per,)
        np.testing.assert_array_equal(osp.low, single.observation_space.low[:per])
        np.testing.assert_array_equal(osp.high, single.observation_space.high[:per])
        assert asp == spaces.Box(-1.0, 1.0, (w,), np.float32)
        assert par.observation_spaces[agent] == osp and par.action_spaces[agent] == asp

    # Observations and rewards are the single env's, slot by slot, step after step.
    rng = np.random.default_rng(0)
    for seed in (3, 4):
        obs, _ = par.reset(seed=seed)
        sobs, _ = single.reset(seed=seed)
        slot = {f"coleader_{a}": s for s, a in enumerate(single.slot_agents) if a >= 0}
        for _ in range(30):
            for agent, o in obs.items():
                s = slot.get(agent)  # None: inactive this episode (observes the padding)
                want = np.zeros(per, np.float32) if s is None else sobs[s * per : (s + 1) * per]
                assert np.array_equal(o, want)
                assert par.observation_space(agent).contains(o)
            acts = _actions(par, rng)
            full = np.zeros(single.action_space.shape, np.float32)
            for agent, a in acts.items():
                if agent in slot:
                    full[slot[agent] * w : (slot[agent] + 1) * w] = a
            obs, rew, term, trunc, _ = par.step(acts)
            sobs, sr, st, _, _ = single.step(full)
            assert set(rew) == set(acts)
            assert all(r == sr for r in rew.values()), "team reward shared by every agent"
            assert all(t == st for t in term.values())
            if st:
                break


def test_missing_and_extra_agents_are_refused_naming_them():
    par = fvsa_env.parallel_env(field="sparse")
    twin = fvsa_env.parallel_env(field="sparse")
    par.reset(seed=1)
    twin.reset(seed=1)
    zero = np.zeros(1, np.float32)
    act = {"coleader_2": np.array([0.7], np.float32)}
    others = ", ".join(f"'coleader_{i}'" for i in (0, 1, 3, 4))
    with pytest.raises(ValueError, match=f"no action for {others} "):
        par.step(act)
    full = {a: zero for a in par.agents} | act
    with pytest.raises(ValueError, match="unknown agents 'coleader_9', 'robot'"):
        par.step({**full, "coleader_9": zero, "robot": zero})
    with pytest.raises(ValueError, match="no action for 'coleader_4'; unknown agent 'x'"):
        par.step({**{a: zero for a in par.agents[:-1]}, "x": zero})
    # nothing stepped: the refused calls left the episode where it was
    for _ in range(3):
        obs, rew, *_ = par.step(full)
        tobs, trew, *_ = twin.step(full)
    assert rew == trew and all(np.array_equal(obs[a], tobs[a]) for a in obs)
    # the action of an agent is its slot's in the single env
    single = FVSAEnv(field="sparse")
    single.reset(seed=1)
    flat = np.zeros(5, np.float32)
    flat[2] = 0.7
    for _ in range(3):
        sobs, sr, *_ = single.step(flat)
    assert np.array_equal(obs["coleader_0"], sobs[: single.obs_per_slot])
    assert rew["coleader_0"] == sr


# ---------------------------------------------------------------------------------------
# Determinism over many steps (parallel_seed_test only checks the first)
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", CONFIG_IDS)
def test_multi_step_determinism(name):
    def run(seed):
        env = fvsa_env.parallel_env(max_cycles=40, **CONFIGS[name])
        rng = np.random.default_rng(123)
        rec = []
        obs, _ = env.reset(seed=seed)
        resets = 0
        for _ in range(150):
            rec.append(obs)
            if not env.agents:
                obs, _ = env.reset()  # unseeded: continues the seeded stream
                resets += 1
                continue
            obs, rew, term, trunc, _ = env.step(_actions(env, rng))
            rec.append((rew, term, trunc))
        rec.append(env.state())
        return rec, resets

    a, resets = run(7)
    b, _ = run(7)
    c, _ = run(8)
    assert resets >= 3
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray):
            assert np.array_equal(x, y)
        elif isinstance(x, tuple):
            assert x == y
        else:
            assert x.keys() == y.keys()
            assert all(np.array_equal(x[k], y[k]) for k in x)
    first_a, first_c = a[0], c[0]
    assert any(not np.array_equal(first_a[k], first_c.get(k, np.zeros(0))) for k in first_a)


# ---------------------------------------------------------------------------------------
# Episode end, state, AEC
# ---------------------------------------------------------------------------------------
def test_truncation_after_max_cycles_with_metrics():
    env = fvsa_env.parallel_env(field="sparse", max_cycles=10, info_dicts=True)
    env.reset(seed=0)
    for t in range(10):
        acts = {a: env.action_space(a).sample() for a in env.agents}
        _, _, term, trunc, info = env.step(acts)
        assert all(v is (t == 9) for v in trunc.values()), t
        assert not any(term.values())
    assert env.agents == []
    for agent_info in info.values():
        assert "metrics" in agent_info and "reward_terms" in agent_info
    with pytest.raises(RuntimeError):
        env.step({})


def test_state_is_observations_plus_every_robot():
    env = fvsa_env.parallel_env(field="dense", formation="grid", n_agents=9)
    obs, _ = env.reset(seed=2)
    for _ in range(5):
        obs, *_ = env.step({a: np.array([0.2], np.float32) for a in env.agents})
    st = env.state()
    single = env.unwrapped_env
    n = single.scenario.n
    assert st.dtype == np.float32 and st.shape == env.state_space.shape
    assert env.state_space.contains(st)
    od = single.observation_space.shape[0]
    assert st.shape == (od + 4 * n,)
    per = single.obs_per_slot
    for agent, o in obs.items():
        s = single.slot_agents.index(int(agent.split("_")[1]))
        assert np.array_equal(st[s * per : (s + 1) * per], o)
    extra = st[od:].reshape(n, 4)
    np.testing.assert_allclose(
        extra[:, :2], (single.positions - single.goals) / 10.0, rtol=1e-6, atol=1e-6
    )
    np.testing.assert_allclose(extra[:, 2:], single.velocities / 2.0, rtol=1e-6, atol=1e-6)


def test_aec_env_matches_the_parallel_env():
    aec = fvsa_env.env(field="sparse", max_cycles=30)
    par = fvsa_env.parallel_env(field="sparse", max_cycles=30)
    aec.reset(seed=5)
    par.reset(seed=5)
    assert aec.possible_agents == par.possible_agents
    rng = np.random.default_rng(1)
    for _ in range(12):
        acts = _actions(par, rng)
        for agent in list(aec.agents):
            assert aec.agent_selection == agent
            aec.step(acts[agent])
        obs, rew, *_ = par.step(acts)
        for agent in par.agents:
            assert np.array_equal(aec.observe(agent), obs[agent])
            assert aec.rewards[agent] == rew[agent]


# ---------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------
def test_bad_actions():
    env = fvsa_env.parallel_env(field="sparse")
    twin = fvsa_env.parallel_env(field="sparse")
    env.reset(seed=0)
    twin.reset(seed=0)
    good = {a: np.zeros(1, np.float32) for a in env.agents}
    with pytest.raises(ValueError, match="coleader_9"):
        env.step({**good, "coleader_9": np.zeros(1, np.float32)})
    with pytest.raises(ValueError, match="coleader_1"):
        env.step({**good, "coleader_1": np.zeros(2, np.float32)})
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match="finite"):
            env.step({**good, "coleader_3": np.array([bad], np.float32)})
    o1, r1, *_ = env.step(good)
    o2, r2, *_ = twin.step(good)
    assert all(np.array_equal(o1[a], o2[a]) for a in o1) and r1 == r2


@pytest.mark.parametrize(
    ("kw", "exc", "name"),
    [
        ({"max_cycles": 0}, ValueError, "max_cycles"),
        ({"dt": -1.0}, ValueError, "dt"),
        ({"field": "swamp"}, ValueError, "field"),
        ({"action_mode": "torque"}, ValueError, "action_mode"),
        ({"residual_scale": float("nan")}, ValueError, "residual_scale"),
        ({"bogus": 1}, TypeError, "bogus"),
    ],
)
def test_bad_kwargs(kw, exc, name):
    with pytest.raises(exc, match=name):
        fvsa_env.parallel_env(**kw)
    with pytest.raises(exc, match=name):
        fvsa_env.env(**kw)
