"""stable-baselines3: ``fvsa_env.sb3.SB3VecEnv`` (centralised and parameter-sharing modes).

SB3 semantics against N single ``FVSA-v0`` envs (same-step reset, ``terminal_observation``,
``TimeLimit.truncated``), the shared-mode layout, observation invariants, bad input, and a
short PPO run in both modes.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

import fvsa_env  # noqa: F401  (registers FVSA-v0)
from fvsa_env import Scenario
from fvsa_env.envs.vector import FVSAVectorEnv
from fvsa_env.sb3 import SB3VecEnv
from tests.helpers.common import collision_scenario


def _check_obs(venv, obs):
    assert isinstance(obs, np.ndarray) and obs.dtype == np.float32
    assert obs.shape == (venv.num_envs, *venv.observation_space.shape)
    assert np.all(np.isfinite(obs))
    assert all(venv.observation_space.contains(row) for row in obs)


# ---------------------------------------------------------------------------------------
# Centralised mode against single envs
# ---------------------------------------------------------------------------------------
CASES = {
    # kwargs, max_episode_steps, steps, action scale (0 = zero actions)
    "time-limit": ({"field": "sparse"}, 15, 50, 1.0),
    "accel-grid": (
        {"field": "dense", "formation": "grid", "n_agents": 9, "action_mode": "accel"},
        12,
        40,
        1.0,
    ),
    "collisions": (
        {"scenario": collision_scenario(), "terminate_on_collision": True},
        200,
        80,
        0.0,
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_vecenv_equals_single_envs_with_same_step_reset(case):
    kw, T, steps, scale = CASES[case]
    n = 3
    venv = SB3VecEnv(n, max_episode_steps=T, seed=20, info_dicts=True, **kw)
    assert isinstance(venv, VecEnv) and venv.num_envs == n
    singles = [gym.make("FVSA-v0", max_episode_steps=T, info_dicts=True, **kw) for _ in range(n)]
    obs = venv.reset()
    _check_obs(venv, obs)
    for i, s in enumerate(singles):
        assert np.array_equal(obs[i], s.reset(seed=20 + i)[0])
    rng = np.random.default_rng(0)
    ends = {"terminated": 0, "truncated": 0}
    for t in range(steps):
        a = (scale * rng.uniform(-1, 1, (n, *venv.action_space.shape))).astype(np.float32)
        obs, rew, done, infos = venv.step(a)
        _check_obs(venv, obs)
        assert rew.shape == (n,) and done.shape == (n,) and done.dtype == bool
        assert len(infos) == n
        for i, s in enumerate(singles):
            o, r, te, tr, si = s.step(a[i])
            info = infos[i]
            assert rew[i] == np.float32(r), (i, t)
            assert info["is_success"] == si["is_success"]
            assert info["reward_terms"] == si["reward_terms"]
            assert bool(done[i]) == (te or tr), (i, t)
            if te or tr:
                ends["terminated" if te else "truncated"] += 1
                assert np.array_equal(info["terminal_observation"], o), (i, t)
                assert info["TimeLimit.truncated"] is (tr and not te)
                assert set(info["metrics"]) >= {"final_goal_error", "obstacle_contacts", "duration"}
                o, _ = s.reset()
            else:
                assert "terminal_observation" not in info
                assert "TimeLimit.truncated" not in info
            assert np.array_equal(obs[i], o), (i, t)
    if case == "collisions":
        assert ends["terminated"] >= n and ends["truncated"] == 0
    else:
        assert ends["truncated"] >= 2 * n and ends["terminated"] == 0


def test_seed_then_reset_matches_the_native_vector_env():
    venv = SB3VecEnv(2, field="medium")
    seeds = venv.seed(11)
    assert list(seeds) == [11, 12]
    obs = venv.reset()
    native = FVSAVectorEnv(num_envs=2, field="medium")
    assert np.array_equal(obs, native.reset(seed=11)[0])
    # The seed is used once: the next reset continues the streams.
    assert np.array_equal(venv.reset(), native.reset()[0])


# ---------------------------------------------------------------------------------------
# Shared (parameter-sharing) mode
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw",
    [
        {"field": "sparse"},
        {"field": "sparse", "formation": "grid", "n_agents": 9, "action_mode": "accel"},
        {"field": "sparse", "formation": "random", "n_agents": 6},
    ],
    ids=["pentagon-nu", "grid9-accel", "random6-nu"],
)
def test_shared_mode_rows_are_coleader_slots(kw):
    n, T = 2, 12
    shared = SB3VecEnv(n, shared=True, max_episode_steps=T, seed=4, **kw)
    central = SB3VecEnv(n, shared=False, max_episode_steps=T, seed=4, **kw)
    slots, per, w = central.slots, central.per, central.width
    assert shared.num_envs == n * slots
    assert shared.observation_space.shape == (per,)
    assert shared.action_space.shape == (w,)
    so, co = shared.reset(), central.reset()
    _check_obs(shared, so)
    assert np.array_equal(so, co.reshape(n * slots, per))
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(30):
        a = rng.uniform(-1, 1, (n * slots, w)).astype(np.float32)
        so, sr, sd, sinfo = shared.step(a)
        co, cr, cd, cinfo = central.step(a.reshape(n, slots * w))
        _check_obs(shared, so)
        assert np.array_equal(so, co.reshape(n * slots, per))
        assert len(sinfo) == n * slots
        for i in range(n):
            rows = slice(i * slots, (i + 1) * slots)
            assert np.all(sr[rows] == cr[i]), "rows of one env share its reward"
            assert np.all(sd[rows] == cd[i]), "rows of one env share its done flag"
            if cd[i]:
                ended += 1
                term = cinfo[i]["terminal_observation"]
                for s in range(slots):
                    info = sinfo[i * slots + s]
                    assert np.array_equal(
                        info["terminal_observation"], term[s * per : (s + 1) * per]
                    )
                    assert info["TimeLimit.truncated"] == cinfo[i]["TimeLimit.truncated"]
    assert ended >= 2 * n


# ---------------------------------------------------------------------------------------
# Bad input and VecEnv plumbing
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("shared", [False, True])
def test_bad_actions(shared):
    venv = SB3VecEnv(2, shared=shared, field="sparse", seed=0)
    twin = SB3VecEnv(2, shared=shared, field="sparse", seed=0)
    venv.reset()
    twin.reset()
    shape = (venv.num_envs, *venv.action_space.shape)
    a = np.zeros(shape, np.float32)
    a[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"actions\[\d+, \d+\]"):
        venv.step(a)
    a[1, 0] = -np.inf
    with pytest.raises(ValueError, match="finite"):
        venv.step(a)
    for bad_shape in [
        (shape[0] - 1, shape[1]),
        (shape[0], shape[1] + 1),
        (shape[0] * shape[1] + 1,),
    ]:
        with pytest.raises(ValueError, match="actions"):
            venv.step(np.zeros(bad_shape, np.float32))
    zero = np.zeros(shape, np.float32)
    o1, r1, *_ = venv.step(zero)
    o2, r2, *_ = twin.step(zero)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)


@pytest.mark.parametrize(
    ("kw", "exc", "name"),
    [
        ({"num_envs": 0}, ValueError, "num_envs"),
        ({"dt": -1.0}, ValueError, "dt"),
        ({"field": "swamp"}, ValueError, "field"),
        ({"formation": "blob"}, ValueError, "formation"),
        ({"action_mode": "torque"}, ValueError, "action_mode"),
        ({"residual_scale": float("nan")}, ValueError, "residual_scale"),
        ({"bogus": 1}, TypeError, "bogus"),
    ],
)
def test_bad_kwargs(kw, exc, name):
    kw = {"num_envs": 2, **kw}
    with pytest.raises(exc, match=name):
        SB3VecEnv(**kw)


def test_vecenv_plumbing_and_vecmonitor():
    venv = SB3VecEnv(2, field="sparse", max_episode_steps=5, seed=0)
    assert venv.get_attr("render_mode") == [None, None]
    assert venv.env_is_wrapped(gym.Wrapper) == [False, False]
    assert isinstance(venv.scenario(1), Scenario)
    mon = VecMonitor(venv)
    mon.reset()
    episodes = []
    for _ in range(11):
        _, _, _, infos = mon.step(np.zeros((2, 5), np.float32))
        episodes += [i["episode"] for i in infos if "episode" in i]
    assert len(episodes) == 4 and all(e["l"] == 5 for e in episodes)


# ---------------------------------------------------------------------------------------
# PPO
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("shared", [False, True], ids=["centralised", "shared"])
def test_short_ppo_training_runs_and_acts(shared):
    torch.manual_seed(0)
    venv = VecMonitor(
        SB3VecEnv(
            4 if not shared else 2, shared=shared, field="sparse", max_episode_steps=100, seed=0
        )
    )
    n_steps = 256 if not shared else 128
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        model = PPO(
            "MlpPolicy",
            venv,
            n_steps=n_steps,
            batch_size=256,
            n_epochs=2,
            seed=0,
            device="cpu",
            policy_kwargs={"net_arch": [32, 32]},
            verbose=0,
        )
        model.learn(total_timesteps=3 * n_steps * venv.num_envs)
    assert model.num_timesteps >= 3000
    assert len(model.ep_info_buffer) > 0, "episodes must end and be monitored"
    obs = venv.reset()
    for deterministic in (True, False):
        act, _ = model.predict(obs, deterministic=deterministic)
        assert act.shape == (venv.num_envs, *venv.action_space.shape)
        assert np.all(act >= -1.0) and np.all(act <= 1.0)
        assert np.all(np.isfinite(act))
        obs, rew, done, _ = venv.step(act)
        assert obs.dtype == np.float32 and np.all(np.isfinite(rew))
