"""``FVSA-v0`` (Gymnasium) and the native ``FVSAVectorEnv``.

Covers the checkers (Gymnasium's and SB3's, warnings as errors), registration, the zero
action = analytic law, the exposed scenario/state, observations/rewards/infos, seeding,
the native vector env against N single envs (NEXT_STEP autoreset), async vectorisation and
pickling, bad input, and rendering.

"""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import fvsa_env
from fvsa_env import Scenario, simulate
from fvsa_env.envs.single import FVSAEnv
from fvsa_env.envs.vector import FVSAVectorEnv
from tests.helpers.common import (
    ENV_DEFAULTS,
    EPISODE_STEPS,
    FIELD_DURATION,
    SCENARIOS,
    assert_saved_scenario_replays,
    collision_scenario,
    obs_shape,
    run_python,
)

#: The reward terms and metrics the environment promises (written here, not read from the code under test).
REWARD_TERM_NAMES = {"progress", "obstacle", "agent", "formation", "effort", "success"}
METRIC_KEYS = {
    "final_goal_error",
    "min_pair_distance",
    "min_obstacle_clearance",
    "formation_error",
    "time_to_converge",
    "control_effort",
    "obstacle_contacts",
    "agent_contacts",
    "path_length",
    "duration",
}

#: Environment configurations of the checker tests: both action modes, a formation with an
#: interior agent (grid, n = 9) and one whose co-leader count varies (random, padded slots).
CONFIGS = {
    "pentagon-nu": {"field": "sparse"},
    "pentagon-accel": {"field": "sparse", "action_mode": "accel"},
    "grid9-nu": {"field": "sparse", "formation": "grid", "n_agents": 9},
    "grid9-accel": {"field": "sparse", "formation": "grid", "n_agents": 9, "action_mode": "accel"},
    "random6-nu": {"field": "sparse", "formation": "random", "n_agents": 6},
    "random6-accel": {
        "field": "sparse",
        "formation": "random",
        "n_agents": 6,
        "action_mode": "accel",
    },
}
CONFIG_IDS = list(CONFIGS)

#: gymnasium's check_env always says this about a wrapped env; it is not about FVSA.
WRAPPED_NOTE = ".*is different from the unwrapped version.*"


def _zeros(env) -> np.ndarray:
    return np.zeros(env.action_space.shape, dtype=np.float32)


def _interior_hit_scenario() -> Scenario:
    """A 3x3 grid translating rigidly (avoid = none) along direction (2, 1) over a small
    obstacle on the path of its centre agent (4, the only interior one): every other agent
    passes >= 1/sqrt(5) - 0.15 m clear of it, so only the interior agent touches it."""
    d = np.array([2.0, 1.0]) / math.sqrt(5.0)
    start = (-10.0 * d).tolist()
    return Scenario.from_dict(
        {
            "formation": {"shape": [[x, y] for y in (0.0, 1.0, 2.0) for x in (0.0, 1.0, 2.0)]},
            "start": {"center": start},
            "goal": {"center": [0.0, 0.0]},
            "obstacles": [{"center": (-5.0 * d).tolist(), "radius": 0.15}],
            "controller": {"avoid": "none"},
        }
    )


def _rollout(env, actions, seed):
    """Reset with ``seed`` and step through ``actions``, resetting (unseeded) when an episode
    ends; returns the records ("reset", obs) and ("step", obs, reward, terminated, truncated)."""
    obs, _ = env.reset(seed=seed)
    out = [("reset", obs.copy())]
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(("step", obs.copy(), r, term, trunc))
        if term or trunc:
            obs, _ = env.reset()
            out.append(("reset", obs.copy()))
    return out


def _same_rollout(a, b) -> bool:
    return len(a) == len(b) and all(
        x[0] == y[0] and np.array_equal(x[1], y[1]) and x[2:] == y[2:]
        for x, y in zip(a, b, strict=True)
    )


# ---------------------------------------------------------------------------------------
# Checkers
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", CONFIG_IDS)
def test_gymnasium_check_env_unwrapped_no_warning(name):
    env = gym.make("FVSA-v0", **CONFIGS[name])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)


@pytest.mark.parametrize("name", CONFIG_IDS)
def test_gymnasium_check_env_made_env_no_warning(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=WRAPPED_NOTE)
        env = gym.make("FVSA-v0", **CONFIGS[name])
        check_env(env)
        env.close()


@pytest.mark.parametrize("name", CONFIG_IDS)
def test_sb3_check_env_no_warning(name):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(FVSAEnv(**CONFIGS[name]), warn=True)


def test_random_formation_has_padded_slots_that_are_inert():
    env = FVSAEnv(field="sparse", formation="random", n_agents=6)
    assert env.n_slots == 6
    padded_seed = None
    for seed in range(200):
        env.reset(seed=seed)
        if -1 in env.slot_agents:
            padded_seed = seed
            break
    assert padded_seed is not None, "no random-6 episode with fewer than 6 co-leaders"
    obs, _ = env.reset(seed=padded_seed)
    slots = env.slot_agents
    per = env.obs_per_slot
    assert sorted(a for a in slots if a >= 0) == env.scenario.coleaders.tolist()
    for s, agent in enumerate(slots):
        block = obs[s * per : (s + 1) * per]
        if agent < 0:
            assert np.all(block == 0.0), "a padded slot's observation must be zeros"
        else:
            assert block[7] == 1.0, "an active slot's flag (index 7) must be 1"
    # An action on a padded slot has no effect.
    pad = [s for s, a in enumerate(slots) if a < 0]
    a = np.zeros(env.action_space.shape, np.float32)
    a[pad] = 1.0
    twin = FVSAEnv(field="sparse", formation="random", n_agents=6)
    twin.reset(seed=padded_seed)
    for _ in range(10):
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = twin.step(_zeros(twin))
    np.testing.assert_array_equal(env.positions, twin.positions)
    assert r1 == r2


# ---------------------------------------------------------------------------------------
# Registration and TimeLimit
# ---------------------------------------------------------------------------------------
def test_registration():
    spec = gym.spec("FVSA-v0")
    assert spec.entry_point == "fvsa_env._entry:make_env"
    assert spec.vector_entry_point == "fvsa_env._entry:make_vector_env"
    assert spec.max_episode_steps == EPISODE_STEPS
    env = gym.make("FVSA-v0", field="sparse")
    assert isinstance(env.unwrapped, FVSAEnv)
    assert env.spec.max_episode_steps == EPISODE_STEPS


def test_make_with_module_prefix_in_fresh_process():
    res = run_python(
        """
        import sys
        import gymnasium as gym
        assert "fvsa_env" not in sys.modules
        env = gym.make("fvsa_env:FVSA-v0", field="sparse")
        obs, info = env.reset(seed=0)
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        print(type(env.unwrapped).__name__, env.spec.max_episode_steps, obs.shape, type(r).__name__)
        v = gym.make_vec("fvsa_env:FVSA-v0", num_envs=2, field="sparse")
        print(type(v).__name__, v.num_envs)
        """
    )
    assert res.returncode == 0, res.stderr
    lines = res.stdout.split("\n")
    assert lines[0] == f"FVSAEnv {EPISODE_STEPS} {obs_shape(field='sparse')} float", lines
    assert lines[1] == "FVSAVectorEnv 2", lines


def _never_converging(**kw):
    # A constant acceleration residual keeps a steady-state offset: no success ever.
    return gym.make("FVSA-v0", field="sparse", action_mode="accel", **kw)


def test_time_limit_truncates_at_the_field_duration():
    env = _never_converging()
    env.reset(seed=4)
    a = np.zeros(env.action_space.shape, np.float32)
    a[0::2] = 1.0
    for t in range(1, EPISODE_STEPS + 1):
        _, _, term, trunc, info = env.step(a)
        assert not term
        assert trunc == (t == EPISODE_STEPS), f"step {t}"


@pytest.mark.parametrize("dt", [0.05, 0.2])
def test_custom_max_episode_steps_and_dt(dt):
    env = _never_converging(max_episode_steps=5, dt=dt)
    assert env.unwrapped.dt == dt
    env.reset(seed=1)
    a = np.ones(env.action_space.shape, np.float32)
    for episode in range(2):
        flags = []
        for _ in range(5):
            _, _, term, trunc, info = env.step(a)
            flags.append((term, trunc))
        assert flags == [(False, False)] * 4 + [(False, True)], episode
        env.reset()


def test_metrics_at_time_limit_truncation():
    """With the registered TimeLimit (the field's duration at the default dt) the truncating
    step carries the metrics; at twice the dt they appear from the field's duration on."""
    for dt in (ENV_DEFAULTS["dt"], 2 * ENV_DEFAULTS["dt"]):
        env = _never_converging(dt=dt, info_dicts=True)
        env.reset(seed=1)
        a = np.ones(env.action_space.shape, np.float32)
        for k in range(EPISODE_STEPS):
            *_, trunc, info = env.step(a)
            if k + 1 < round(FIELD_DURATION / dt):
                assert "metrics" not in info
        assert trunc
        assert METRIC_KEYS <= set(info["metrics"])
        assert info["metrics"]["duration"] == pytest.approx(EPISODE_STEPS * dt)


def test_metrics_on_demand_with_a_custom_time_limit():
    """A shorter custom TimeLimit is invisible to the env: the metrics are then read with
    env.unwrapped.metrics() (documented), and they cover the steps taken."""
    env = _never_converging(dt=0.1, max_episode_steps=5)
    env.reset(seed=1)
    a = np.ones(env.action_space.shape, np.float32)
    for _ in range(5):
        *_, trunc, info = env.step(a)
    assert trunc
    m = env.unwrapped.metrics()
    assert METRIC_KEYS <= set(m)
    assert m["duration"] == pytest.approx(0.5)


# ---------------------------------------------------------------------------------------
# Zero action = analytic law
# ---------------------------------------------------------------------------------------
def _zero_action_episode(env, seed):
    env.reset(seed=seed)
    u = env.unwrapped
    pos, vel = [u.positions], [u.velocities]
    zero = _zeros(env)
    while True:
        _, _, term, trunc, _ = env.step(zero)
        pos.append(u.positions)
        vel.append(u.velocities)
        if term or trunc:
            break
    return np.array(pos), np.array(vel), u.scenario


ZERO_CASES = [
    ("sparse", 0, {}),
    ("sparse", 1, {}),
    ("dense", 2, {}),
    ("gap", 3, {}),
    ("medium", 4, {"action_mode": "accel"}),
    ("sparse", 5, {"formation": "grid", "n_agents": 9}),
    ("sparse", 6, {"formation": "random", "n_agents": 6}),
    ("sparse", 7, {"formation": "ring", "n_agents": 12, "dt": 0.1}),
    ("dense", 8, {"sim": {"method": "ark3"}}),
    ("medium", 9, {"sim": {"method": "ark5"}, "formation": "ring", "n_agents": 10}),
]


@pytest.mark.parametrize(("field", "seed", "extra"), ZERO_CASES)
def test_zero_action_reproduces_simulate_on_random_fields(field, seed, extra):
    env = gym.make("FVSA-v0", field=field, **extra)
    pos, vel, scn = _zero_action_episode(env, seed)
    assert scn.dt == env.unwrapped.dt
    assert scn.to_dict()["sim"]["method"] == extra.get("sim", {}).get("method", "ark4")
    ref = simulate(scn)
    k = min(len(pos), len(ref.positions))
    assert k >= 50, "episode too short to compare"
    assert np.array_equal(pos[:k], ref.positions[:k])
    assert np.array_equal(vel[:k], ref.velocities[:k])


@pytest.mark.parametrize(
    "scenario",
    [
        "fig3_one_obstacle.toml",
        "fig5_two_close_obstacles.toml",
        "dict",
        "path",
    ],
)
def test_zero_action_reproduces_simulate_on_a_fixed_scenario(scenario):
    if scenario == "dict":
        kw = {"scenario": collision_scenario().to_dict()}
    elif scenario == "path":
        kw = {"scenario": str(SCENARIOS / "fig4_two_distant_obstacles.toml")}
    else:
        kw = {"scenario": Scenario.load(SCENARIOS / scenario)}
    env = gym.make("FVSA-v0", **kw)
    for seed in (0, 1):
        pos, vel, scn = _zero_action_episode(env, seed)
        ref = simulate(scn)
        k = min(len(pos), len(ref.positions))
        assert k >= 50
        assert np.array_equal(pos[:k], ref.positions[:k])
        assert np.array_equal(vel[:k], ref.velocities[:k])
    if scenario not in ("dict", "path"):
        # The fixed scenario is used as given (its controller, shape, obstacles, start).
        given = kw["scenario"].to_dict()
        got = env.unwrapped.scenario.to_dict()
        for key in ("formation", "start", "goal", "controller", "obstacles"):
            assert got[key] == given[key], key


@pytest.mark.parametrize("mode", ["nu", "accel"])
def test_nonzero_action_changes_the_trajectory(mode):
    env = gym.make("FVSA-v0", field="sparse", action_mode=mode)
    env.reset(seed=11)
    ref = simulate(env.unwrapped.scenario)
    a = np.full(env.action_space.shape, 0.5, np.float32)
    for _ in range(5):
        env.step(a)
    assert not np.allclose(env.unwrapped.positions, ref.positions[5], atol=1e-6)


@pytest.mark.parametrize("mode", ["nu", "accel"])
def test_actions_outside_the_box_are_clipped(mode):
    e1 = FVSAEnv(field="sparse", action_mode=mode)
    e2 = FVSAEnv(field="sparse", action_mode=mode)
    e1.reset(seed=2)
    e2.reset(seed=2)
    big = np.full(e1.action_space.shape, 3.0, np.float32)
    big[0] = -7.0
    one = np.clip(big, -1.0, 1.0)
    for _ in range(5):
        o1, r1, *_ = e1.step(big)
        o2, r2, *_ = e2.step(one)
        assert np.array_equal(o1, o2) and r1 == r2


# ---------------------------------------------------------------------------------------
# Exposed scenario and state
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_scenario_is_an_ordinary_replayable_scenario(tmp_path, suffix):
    env = gym.make("FVSA-v0", field="medium")
    env.reset(seed=21)
    scn = env.unwrapped.scenario
    assert isinstance(scn, Scenario)
    assert_saved_scenario_replays(scn, tmp_path / f"episode{suffix}", duration=3.0)


def test_state_properties():
    env = gym.make("FVSA-v0", field="sparse", formation="grid", n_agents=9, dt=0.1)
    env.reset(seed=3)
    u = env.unwrapped
    scn = u.scenario
    assert u.dt == 0.1 and isinstance(u.dt, float)
    assert scn.dt == 0.1
    for arr in (u.positions, u.velocities, u.goals):
        assert arr.shape == (9, 2) and arr.dtype == np.float64
    np.testing.assert_array_equal(u.positions, scn.start_positions)
    np.testing.assert_array_equal(u.velocities, np.zeros((9, 2)))
    np.testing.assert_array_equal(u.goals, scn.goals)
    # The arrays are copies: writing to them does not move the robots.
    p = u.positions
    p[:] = 1e6
    assert not np.any(u.positions == 1e6)
    env.step(_zeros(env))
    assert not np.array_equal(u.positions, scn.start_positions)
    assert np.any(u.velocities != 0.0)


def test_seeded_reset_is_the_field_of_that_seed():
    # The env's analytic law uses the gains tuned for the preset (fvsa_env.gains).
    from fvsa_env.gains import tuned_gains

    env = gym.make("FVSA-v0", field="dense", formation="wedge", n_agents=7)
    _, info = env.reset(seed=1234)
    want = Scenario.random(
        info["episode_seed"],
        formation="wedge",
        field="dense",
        n_agents=7,
        controller=tuned_gains("wedge", "dense"),
    )
    assert env.unwrapped.scenario == want


# ---------------------------------------------------------------------------------------
# Observations, rewards, infos
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["pentagon-nu", "grid9-accel", "random6-nu"])
@pytest.mark.parametrize("field", ["dense", "gap"])
def test_observations_rewards_infos_along_random_episodes(name, field):
    kw = {**CONFIGS[name], "field": field}
    env = gym.make("FVSA-v0", max_episode_steps=60, info_dicts=True, **kw)
    env.action_space.seed(0)
    space = env.observation_space
    assert space.dtype == np.float32
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    obs, info = env.reset(seed=5)
    ends = 0
    prev = obs
    for _ in range(150):
        assert obs.dtype == np.float32 and obs.shape == space.shape
        assert np.all(np.isfinite(obs))
        assert space.contains(obs)
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert not np.shares_memory(obs, prev)
        prev = obs
        assert type(r) is float and type(term) is bool and type(trunc) is bool
        terms = info["reward_terms"]
        assert set(terms) == REWARD_TERM_NAMES
        assert all(type(v) is float for v in terms.values())
        assert math.isclose(sum(terms.values()), r, rel_tol=1e-12, abs_tol=1e-12)
        assert type(info["is_success"]) is bool
        assert type(info["collided"]) is bool
        if term:
            assert METRIC_KEYS <= set(info["metrics"])
        # (metrics at truncation: see test_metrics_at_time_limit_truncation)
        if term or trunc:
            ends += 1
            obs, _ = env.reset()
        else:
            assert "metrics" not in info
    assert ends >= 2


def test_observation_matches_the_documented_table():
    env = FVSAEnv(field="dense", k_obstacles=3)
    per = env.obs_per_slot
    assert per == 8 + 6 * 3
    env.reset(seed=8)
    a = np.linspace(-1, 1, env.action_space.shape[0]).astype(np.float32)
    for _ in range(30):
        obs, *_ = env.step(a)
    scn = env.scenario
    radii = scn.obstacles[:, 2]
    q, v, c = env.positions, env.velocities, env.goals
    for s, i in enumerate(env.slot_agents):
        o = obs[s * per : (s + 1) * per].astype(np.float64)
        e = q[i] - c[i]
        np.testing.assert_allclose(o[0:2], e / 10.0, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(o[2:4], v[i] / 2.0, rtol=1e-6, atol=1e-6)
        alpha = scn.to_dict()["controller"]["alpha"]
        np.testing.assert_allclose(o[4:6], (v[i] + alpha * e) / 10.0, rtol=1e-6, atol=1e-6)
        assert o[6] == pytest.approx(np.arcsinh(env.nu[i]) / 4.0, rel=1e-5, abs=1e-6)
        assert o[7] == 1.0
        obst = o[8:].reshape(3, 6)
        present = obst[:, 5] == 1.0
        assert present.sum() == min(3, len(radii))
        clear = obst[present, 3]
        assert np.all(np.diff(clear) >= 0), "obstacles must be nearest first"
        for f in obst[present]:
            centre = q[i] + 10.0 * f[0:2]
            r = 5.0 * f[2]
            j = int(np.argmin(np.linalg.norm(scn.obstacles[:, :2] - centre, axis=1)))
            assert scn.obstacles[j, 2] == pytest.approx(r, rel=1e-5)
            assert f[3] == pytest.approx(
                (np.linalg.norm(q[i] - scn.obstacles[j, :2]) - r) / 5.0, abs=1e-5
            )
            assert f[4] in (-1.0, 1.0)


def test_observations_are_order_one():
    env = gym.make("FVSA-v0", field="medium")
    env.action_space.seed(1)
    allobs = []
    obs, _ = env.reset(seed=9)
    for _ in range(600):
        allobs.append(obs)
        obs, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            obs, _ = env.reset()
    x = np.abs(np.array(allobs))
    bound = env.observation_space.high[0]
    assert np.mean(x >= bound) < 0.01, "features saturate at the bound too often"
    assert np.percentile(x, 99) < 5.0


def test_success_terminates_with_bonus_when_every_agent_is_home_and_slow():
    env = gym.make(
        "FVSA-v0", field="empty", goal_tolerance=0.1, speed_tolerance=0.1, info_dicts=True
    )
    env.reset(seed=0)
    u = env.unwrapped
    for _ in range(600):
        _, r, term, trunc, info = env.step(_zeros(env))
        if term or trunc:
            break
    assert term and not trunc, "the analytic law must reach the goal of an empty field"
    assert info["is_success"] is True
    assert info["reward_terms"]["success"] == 10.0
    assert np.linalg.norm(u.positions - u.goals, axis=1).max() < 0.1
    assert np.linalg.norm(u.velocities, axis=1).max() < 0.1
    assert "metrics" in info


@pytest.mark.parametrize("terminate", [True, False])
def test_collision_penalty_and_terminate_on_collision(terminate):
    env = gym.make(
        "FVSA-v0", scenario=collision_scenario(), terminate_on_collision=terminate, info_dicts=True
    )
    env.reset(seed=0)
    hit = None
    for t in range(200):
        _, r, term, trunc, info = env.step(_zeros(env))
        if info["collided"]:
            hit = t
            break
        assert not term
    assert hit is not None, "the formation must hit the obstacle on its path"
    assert info["reward_terms"]["obstacle"] < 0.0
    assert info["is_success"] is False
    assert term is terminate
    if terminate:
        assert info["metrics"]["obstacle_contacts"] >= 1


def test_obstacle_penalty_counts_interior_agents():
    env = FVSAEnv(scenario=_interior_hit_scenario(), info_dicts=True)
    env.reset(seed=0)
    assert 4 not in env.scenario.coleaders.tolist()
    penalised = False
    for _ in range(300):
        _, _, term, _, info = env.step(_zeros(env))
        penalised |= info["reward_terms"]["obstacle"] < 0.0
        if term:
            break
    m = env.metrics()
    assert m["obstacle_contacts_coleaders"] == 0
    assert m["obstacle_contacts_interior"] >= 1
    assert penalised, "an interior robot inside an obstacle must be penalised"


def test_sim_settings_reach_every_episode():
    """The `sim` kwarg sets the integrator settings of every episode's scenario: given at the
    scenario's defaults it is the same episode bit for bit; a looser velocity tolerance is
    the episode of that scenario (simulate of env.scenario, sample for sample), with fewer
    substeps."""

    def run(**kw):
        env = FVSAEnv(field="sparse", **kw)
        env.reset(seed=3)
        obs, subs = [], 0
        for _ in range(40):
            o, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
            obs.append(o)
            subs += env.unwrapped._core.last_substeps
        return env, np.array(obs), subs

    env0, base, subs0 = run()
    d = env0.scenario.to_dict()["sim"]
    _, same, subs_same = run(sim={"rtol": d["rtol"], "atol": d["atol"]})
    assert np.array_equal(base, same) and subs_same == subs0
    env1, loose, subs1 = run(sim={"atol_velocity": 1e-4})
    assert env1.scenario.to_dict()["sim"]["atol_velocity"] == 1e-4
    assert env1.scenario.to_dict()["sim"]["rtol"] == d["rtol"]
    assert subs1 < subs0
    assert not np.array_equal(base, loose)


def test_reward_weights_scale_their_terms():
    base = FVSAEnv(field="sparse")
    scaled = FVSAEnv(
        field="sparse", reward_weights={"progress": 2.0, "formation": 0.0, "effort": 1.0}
    )
    base.reset(seed=3)
    scaled.reset(seed=3)
    a = np.full(base.action_space.shape, 0.5, np.float32)
    for _ in range(5):
        *_, ib = base.step(a)
        *_, isc = scaled.step(a)
        tb, ts = base.reward_terms(), scaled.reward_terms()
        assert ts["progress"] == pytest.approx(2.0 * tb["progress"], rel=1e-12)
        assert ts["formation"] == 0.0
        assert ts["effort"] == pytest.approx(100.0 * tb["effort"], rel=1e-12)
        assert tb["effort"] == pytest.approx(-0.01 * 0.25, rel=1e-12)


# ---------------------------------------------------------------------------------------
# Seeding
# ---------------------------------------------------------------------------------------
def _actions(env, n, seed):
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, env.action_space.shape).astype(np.float32) for _ in range(n)]


@pytest.mark.parametrize(
    "kw", [{"field": "medium"}, {"field": "sparse", "formation": "random", "n_agents": 7}]
)
def test_same_seed_same_episodes_across_resets(kw):
    e1 = gym.make("FVSA-v0", max_episode_steps=25, **kw)
    e2 = gym.make("FVSA-v0", max_episode_steps=25, **kw)
    acts = _actions(e1, 120, 0)
    r1, r2 = _rollout(e1, acts, seed=42), _rollout(e2, acts, seed=42)
    assert sum(1 for x in r1 if x[0] == "reset") >= 4
    assert _same_rollout(r1, r2)
    r3 = _rollout(gym.make("FVSA-v0", max_episode_steps=25, **kw), acts, seed=43)
    assert not np.array_equal(r1[0][1], r3[0][1])
    assert not _same_rollout(r1, r3)


def test_unseeded_reset_after_seeded_reset_continues_deterministically():
    e1 = gym.make("FVSA-v0", field="medium")
    e2 = gym.make("FVSA-v0", field="medium")
    o1, _ = e1.reset(seed=7)
    for a in _actions(e1, 13, 1):
        e1.step(a)
    n1, _ = e1.reset()
    s1 = e1.unwrapped.scenario
    e2.reset(seed=7)
    n2, _ = e2.reset()  # how far the first episode went does not matter
    assert np.array_equal(n1, n2)
    assert e2.unwrapped.scenario == s1
    assert not np.array_equal(n1, o1), "the next episode must be a new field"
    # Re-seeding restarts the stream.
    o3, _ = e1.reset(seed=7)
    assert np.array_equal(o3, o1)


def test_unseeded_first_resets_differ():
    a = gym.make("FVSA-v0", field="medium")
    b = gym.make("FVSA-v0", field="medium")
    oa, _ = a.reset()
    ob, _ = b.reset()
    assert not np.array_equal(oa, ob)


# ---------------------------------------------------------------------------------------
# The native vector env
# ---------------------------------------------------------------------------------------
def test_make_vec_returns_the_native_vector_env():
    v = gym.make_vec("FVSA-v0", num_envs=3, field="sparse")
    assert isinstance(v, FVSAVectorEnv)
    assert v.num_envs == 3
    assert v.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert v.max_episode_steps == EPISODE_STEPS
    single = gym.make("FVSA-v0", field="sparse")
    assert v.single_observation_space == single.observation_space
    assert v.single_action_space == single.action_space
    assert v.observation_space.shape == (3, *single.observation_space.shape)
    assert v.action_space.shape == (3, *single.action_space.shape)
    obs, _ = v.reset(seed=0)
    assert obs.dtype == np.float32 and v.observation_space.contains(obs)


VEC_CASES = {
    # (env kwargs, max_episode_steps, steps, random actions?)
    "truncations": ({"field": "sparse"}, 20, 65, True),
    "accel-grid": (
        {"field": "dense", "formation": "grid", "n_agents": 9, "action_mode": "accel"},
        15,
        50,
        True,
    ),
    "random-formation": ({"field": "sparse", "formation": "random", "n_agents": 6}, 12, 40, True),
    "limited-sensing": ({"field": "dense", "sensing_range": 2.5}, 15, 50, True),
    "saturation": ({"field": "dense", "u_max": 3.0, "action_mode": "accel"}, 15, 50, True),
    "lidar": ({"field": "dense", "observation": "lidar", "lidar_rays": 24}, 15, 50, True),
    "perturbations": (
        {
            "field": "dense",
            "obs_noise_position": 0.05,
            "obs_noise_velocity": 0.02,
            "action_noise": 0.2,
            "disturbance_std": 1.0,
            "disturbance_hold": 0.1,
        },
        15,
        50,
        True,
    ),
    "randomization": (
        {
            "field": "dense",
            "randomize_mass": 1.5,
            "randomize_spring": 1.5,
            "randomize_radius": 1.3,
            "action_noise": 0.1,
        },
        15,
        50,
        True,
    ),
    "terminations": ({"field": "empty", "alpha": 1.0, "b": 1.0}, 400, 330, False),
}


def _compare_vector_with_singles(kw, T, steps, random_actions, n=3, seed=100, threads=0):
    v = gym.make_vec(
        "FVSA-v0", num_envs=n, max_episode_steps=T, threads=threads, info_dicts=True, **kw
    )
    singles = [gym.make("FVSA-v0", max_episode_steps=T, info_dicts=True, **kw) for _ in range(n)]
    obs, _ = v.reset(seed=seed)
    for i, s in enumerate(singles):
        o, _ = s.reset(seed=seed + i)
        assert np.array_equal(obs[i], o)
    rng = np.random.default_rng(seed)
    done = [False] * n
    counts = {"reset": 0, "terminated": 0, "truncated": 0}
    for t in range(steps):
        if random_actions:
            a = rng.uniform(-1.5, 1.5, v.action_space.shape).astype(np.float32)
        else:
            a = np.zeros(v.action_space.shape, np.float32)
            a[[i for i in range(n) if done[i]]] = 1.0  # must be ignored
        obs, rew, term, trunc, info = v.step(a)
        assert obs.dtype == np.float32 and obs.shape == v.observation_space.shape
        assert rew.shape == (n,) and term.dtype == bool and trunc.dtype == bool
        for key in ("is_success", "collided", "reward_terms"):
            assert info["_" + key].dtype == bool and info["_" + key].shape == (n,)
        ended = np.zeros(n, bool)
        for i, s in enumerate(singles):
            if done[i]:
                o, _ = s.reset()
                done[i] = False
                counts["reset"] += 1
                assert np.array_equal(obs[i], o), f"autoreset obs env {i} step {t}"
                assert rew[i] == 0.0 and not term[i] and not trunc[i]
                assert not info["_is_success"][i] and not info["_reward_terms"][i]
                continue
            o, r, te, tr, si = s.step(a[i])
            assert np.array_equal(obs[i], o), f"obs env {i} step {t}"
            assert rew[i] == r and term[i] == te and trunc[i] == tr, (i, t)
            assert info["_is_success"][i] and info["is_success"][i] == si["is_success"]
            assert info["_reward_terms"][i]
            for k, val in si["reward_terms"].items():
                assert info["reward_terms"][k][i] == val
            if te or tr:
                ended[i] = True
                done[i] = True
                counts["terminated"] += te
                counts["truncated"] += tr
                # the engine's metrics of the ended episode (the single env's info lacks
                # them at truncation: see test_metrics_at_time_limit_truncation)
                for k, val in s.unwrapped.metrics().items():
                    got = info["metrics"][k][i]
                    if val is None:
                        assert math.isnan(got), k
                    else:
                        assert got == val, k
        if ended.any():
            np.testing.assert_array_equal(info["_metrics"], ended)
        else:
            assert "metrics" not in info or not info["_metrics"].any()
    return counts


@pytest.mark.parametrize("case", list(VEC_CASES))
def test_vector_env_equals_single_envs_step_for_step(case):
    kw, T, steps, random_actions = VEC_CASES[case]
    counts = _compare_vector_with_singles(kw, T, steps, random_actions)
    assert counts["reset"] >= 3
    if case == "terminations":
        assert counts["terminated"] >= 3
    else:
        assert counts["truncated"] >= 3


def test_vector_env_reports_collisions_like_the_single_env():
    kw = {"scenario": collision_scenario()}
    v = FVSAVectorEnv(num_envs=2, max_episode_steps=100, info_dicts=True, **kw)
    s = FVSAEnv(info_dicts=True, **kw)
    v.reset(seed=0)
    s.reset(seed=0)
    seen = False
    for _ in range(40):
        _, _, _, _, vi = v.step(np.zeros(v.action_space.shape, np.float32))
        *_, si = s.step(np.zeros(s.action_space.shape, np.float32))
        seen |= si["collided"]
        assert bool(vi["collided"][0]) == si["collided"]
    assert seen


def test_episode_collided_and_contacts_so_far_are_the_episodes():
    # the formation runs through the obstacle: `collided` is true while it is in contact
    # and false again once through; `episode_collided` stays true, and `contacts_so_far` is
    # the metrics' contact events at every step, in every env
    kw = {"scenario": collision_scenario()}
    s = FVSAEnv(**kw)
    v = FVSAVectorEnv(num_envs=2, max_episode_steps=120, **kw)
    p = fvsa_env.parallel_env(max_cycles=120, **kw)
    s.reset(seed=0)
    v.reset(seed=0)
    p.reset(seed=0)
    during, after = False, False
    for _ in range(120):
        *_, si = s.step(_zeros(s))
        *_, vi = v.step(np.zeros(v.action_space.shape, np.float32))
        *_, pi = p.step({a: np.zeros(1, np.float32) for a in p.agents})
        m = s.metrics()
        assert type(si["episode_collided"]) is bool and type(si["contacts_so_far"]) is int
        assert si["contacts_so_far"] == m["obstacle_contacts"] + m["agent_contacts"]
        assert si["episode_collided"] is (si["contacts_so_far"] > 0)
        assert not si["collided"] or si["episode_collided"]
        during |= si["collided"]
        after |= during and not si["collided"] and si["episode_collided"]
        assert vi["contacts_so_far"].dtype == np.int64
        assert vi["contacts_so_far"][0] == si["contacts_so_far"]
        assert bool(vi["episode_collided"][0]) is si["episode_collided"]
        for info in pi.values():
            assert info["contacts_so_far"] == si["contacts_so_far"]
            assert info["episode_collided"] is si["episode_collided"]
    assert during and after, "the episode must have steps in contact and steps after it"
    assert si["contacts_so_far"] >= 1 and not si["collided"]


def test_vector_threads_do_not_change_results():
    kw = {"field": "dense", "formation": "ring", "n_agents": 10}
    outs = []
    for threads in (1, 2):
        v = FVSAVectorEnv(num_envs=4, threads=threads, max_episode_steps=15, **kw)
        rng = np.random.default_rng(3)
        rec = [v.reset(seed=9)[0]]
        for _ in range(40):
            o, r, te, tr, _ = v.step(rng.uniform(-1, 1, v.action_space.shape).astype(np.float32))
            rec += [o, r, te, tr]
        outs.append(rec)
    assert all(np.array_equal(a, b) for a, b in zip(*outs, strict=True))


def test_vector_unseeded_reset_continues_deterministically():
    a = FVSAVectorEnv(num_envs=2, field="sparse")
    b = FVSAVectorEnv(num_envs=2, field="sparse")
    a.reset(seed=5)
    b.reset(seed=5)
    oa, _ = a.reset()
    ob, _ = b.reset()
    assert np.array_equal(oa, ob)
    s = gym.make("FVSA-v0", field="sparse")
    s.reset(seed=6)
    o, _ = s.reset()
    assert np.array_equal(oa[1], o)


def test_vector_extras_and_render():
    v = FVSAVectorEnv(num_envs=2, field="sparse", render_mode="rgb_array")
    v.reset(seed=0)
    s = FVSAEnv(field="sparse")
    s.reset(seed=1)
    assert v.scenario(1) == s.scenario
    np.testing.assert_array_equal(v.positions(1), s.positions)
    frames = v.render()
    assert len(frames) == 2
    for f in frames:
        assert f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3


# ---------------------------------------------------------------------------------------
# Async vectorisation and pickling
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_sync_and_async_match_the_native_vector_env(mode):
    kw = {"field": "sparse"}
    env = gym.make_vec("FVSA-v0", num_envs=2, vectorization_mode=mode, **kw)
    try:
        assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        native = FVSAVectorEnv(num_envs=2, **kw)
        o, _ = env.reset(seed=3)
        on, _ = native.reset(seed=3)
        assert np.array_equal(o, on)
        rng = np.random.default_rng(0)
        for _ in range(8):
            a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            o, r, te, tr, _ = env.step(a)
            on, rn, ten, trn, _ = native.step(a)
            assert np.array_equal(o, on) and np.array_equal(r, rn)
        o, _ = env.reset(seed=4)
        on, _ = native.reset(seed=4)
        assert np.array_equal(o, on)
    finally:
        env.close()


@pytest.mark.filterwarnings("ignore:.*Calling `close` while waiting")
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_sync_and_async_autoreset_like_the_native_vector_env(mode):
    kw = {"field": "sparse", "max_episode_steps": 5}
    env = gym.make_vec("FVSA-v0", num_envs=2, vectorization_mode=mode, **kw)
    try:
        native = FVSAVectorEnv(num_envs=2, **kw)
        o, _ = env.reset(seed=3)
        on, _ = native.reset(seed=3)
        rng = np.random.default_rng(1)
        truncated = []
        for _ in range(14):
            a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            o, r, te, tr, _ = env.step(a)
            on, rn, ten, trn, _ = native.step(a)
            assert np.array_equal(o, on) and np.array_equal(r, rn)
            assert np.array_equal(te, ten) and np.array_equal(tr, trn)
            truncated.append(tr.tolist())
        # NEXT_STEP: the 5th step truncates, the 6th resets, five more steps truncate again
        assert truncated == [[k in (4, 10)] * 2 for k in range(14)]
        o, _ = env.reset(seed=4)
        on, _ = native.reset(seed=4)
        assert np.array_equal(o, on)
    finally:
        env.close(**({"terminate": True} if mode == "async" else {}))


def test_pickle_gives_a_working_env_with_the_same_kwargs():
    kw = {"field": "gap", "formation": "wedge", "n_agents": 6, "action_mode": "accel", "dt": 0.1}
    env = FVSAEnv(**kw)
    env.reset(seed=1)
    env.step(_zeros(env))
    clone = pickle.loads(pickle.dumps(env))
    assert isinstance(clone, FVSAEnv)
    assert clone._kwargs == env._kwargs
    assert clone.observation_space == env.observation_space
    assert clone.action_space == env.action_space
    o1, _ = env.reset(seed=5)
    o2, _ = clone.reset(seed=5)
    assert np.array_equal(o1, o2)
    a = np.full(env.action_space.shape, 0.3, np.float32)
    assert env.step(a)[1] == clone.step(a)[1]
    # The made (wrapped) env pickles too.
    made = gym.make("FVSA-v0", **kw)
    made2 = pickle.loads(pickle.dumps(made))
    assert np.array_equal(made.reset(seed=2)[0], made2.reset(seed=2)[0])


def test_pickled_env_with_a_fixed_scenario_replays_exactly():
    scn = Scenario.random(3, field="medium", controller={"nu_gain": 10.0})
    env = FVSAEnv(scenario=scn)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.scenario == env.scenario
    env.reset(seed=0)
    clone.reset(seed=0)
    for _ in range(100):
        env.step(_zeros(env))
        clone.step(_zeros(clone))
    assert np.array_equal(env.positions, clone.positions)


# ---------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------
BAD_VALUES = [
    ({"dt": -0.05}, "dt"),
    ({"dt": 0.0}, "dt"),
    ({"dt": float("nan")}, "dt"),
    ({"dt": float("inf")}, "dt"),
    ({"field": "swamp"}, "field"),
    ({"formation": "blob"}, "formation"),
    ({"action_mode": "torque"}, "action_mode"),
    ({"residual_scale": float("nan")}, "residual_scale"),
    ({"residual_scale": -1.0}, "residual_scale"),
    ({"n_agents": 1, "formation": "grid"}, "n_agents"),
    ({"n_agents": 7}, "n_agents"),  # the pentagon has 5
    ({"k_obstacles": -1}, "k_obstacles"),
    ({"goal_tolerance": 0.0}, "goal_tolerance"),
    ({"speed_tolerance": -1.0}, "speed_tolerance"),
    ({"formation_size": -1.0}, "formation_size"),
    ({"nu_gain": float("nan")}, "nu_gain"),
    ({"avoid": "sometimes"}, "avoid"),
    ({"sim": {"method": "rk4"}}, "sim.method"),
    ({"reward_weights": {"progress": float("nan")}}, "reward_weights.progress"),
    ({"reward_weights": {"bonus": 1.0}}, "reward_weights.bonus"),
    ({"sim": {"rtol": 0.0}}, "sim.rtol"),
    ({"sim": {"atol_velocity": float("nan")}}, "sim.atol_velocity"),
    ({"sim": {"max_substep": 1e-12}}, "sim.max_substep"),
    ({"sim": {"dt": 0.1}}, "sim.dt"),
    ({"field": {"preset": "sparse", "n_obstacles": -3}}, "field.n_obstacles"),
    ({"scenario": "fig3", "field": "sparse"}, "field"),
]
BAD_TYPES = [
    ({"unknown_kwarg": 1}, "unknown_kwarg"),
    ({"dt": "0.05"}, "dt"),
    ({"n_agents": 6.5, "formation": "ring"}, "n_agents"),
    ({"terminate_on_collision": "yes"}, "terminate_on_collision"),
]


def _fix(kw):
    if kw.get("scenario") == "fig3":
        return {**kw, "scenario": Scenario.load(SCENARIOS / "fig3_one_obstacle.toml")}
    return kw


@pytest.mark.parametrize("make", ["single", "gym.make", "vector"])
@pytest.mark.parametrize(("kw", "name"), BAD_VALUES, ids=[n for _, n in BAD_VALUES])
def test_bad_kwarg_values_raise_value_error_naming_the_kwarg(make, kw, name):
    ctor = {
        "single": FVSAEnv,
        "gym.make": lambda **k: gym.make("FVSA-v0", **k),
        "vector": lambda **k: gym.make_vec("FVSA-v0", num_envs=2, **k),
    }[make]
    with pytest.raises(ValueError) as ei:
        ctor(**_fix(kw))
    assert name in str(ei.value)


@pytest.mark.parametrize("make", ["single", "vector"])
@pytest.mark.parametrize(("kw", "name"), BAD_TYPES, ids=[n for _, n in BAD_TYPES])
def test_bad_kwarg_types_raise_type_error_naming_the_kwarg(make, kw, name):
    ctor = FVSAEnv if make == "single" else (lambda **k: FVSAVectorEnv(num_envs=2, **k))
    with pytest.raises(TypeError) as ei:
        ctor(**kw)
    assert name in str(ei.value)


def test_bad_render_mode_and_num_envs():
    with pytest.raises(ValueError, match="render_mode"):
        FVSAEnv(render_mode="ascii")
    with pytest.raises(ValueError, match="render_mode"):
        FVSAVectorEnv(num_envs=2, render_mode="ascii")
    with pytest.raises(ValueError, match="num_envs"):
        FVSAVectorEnv(num_envs=0)


@pytest.mark.parametrize("mode", ["nu", "accel"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_actions_raise_value_error_naming_the_index(mode, bad):
    env = gym.make("FVSA-v0", field="sparse", action_mode=mode)
    twin = gym.make("FVSA-v0", field="sparse", action_mode=mode)
    env.reset(seed=0)
    twin.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    a[3] = bad
    with pytest.raises(ValueError, match=r"action\[3\]"):
        env.step(a)
    # Nothing happened: the env goes on exactly like one that never saw the bad action.
    o1, r1, *_ = env.step(_zeros(env))
    o2, r2, *_ = twin.step(_zeros(twin))
    assert np.array_equal(o1, o2) and r1 == r2


@pytest.mark.parametrize("shape", [(4,), (6,), (1, 5), (5, 1), (), (2, 5)])
def test_wrong_action_shapes_raise_value_error(shape):
    env = FVSAEnv(field="sparse")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(shape, np.float32))
    env.step(np.zeros(5, np.float32))  # still usable
    env.step([0.0] * 5)  # a plain list of the right length is fine


def test_vector_env_bad_actions():
    v = FVSAVectorEnv(num_envs=3, field="sparse")
    twin = FVSAVectorEnv(num_envs=3, field="sparse")
    v.reset(seed=0)
    twin.reset(seed=0)
    a = np.zeros(v.action_space.shape, np.float32)
    a[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1, 2\]"):
        v.step(a)
    a[1, 2] = np.inf
    with pytest.raises(ValueError, match=r"actions\[1, 2\]"):
        v.step(a)
    for shape in [(2, 5), (3, 4), (15,), (3, 5, 1)]:
        with pytest.raises(ValueError, match="actions"):
            v.step(np.zeros(shape, np.float32))
    # (FVSAVectorEnv means to raise TypeError here, but VectorEnv.reset's own seeding raises
    # gymnasium.error.Error first)
    with pytest.raises((TypeError, gym.error.Error), match="[Ss]eed"):
        v.reset(seed=[1, 2, 3])
    zero = np.zeros(v.action_space.shape, np.float32)
    o1, r1, *_ = v.step(zero)
    o2, r2, *_ = twin.step(zero)
    assert np.array_equal(o1, o2) and np.array_equal(r1, r2)


# ---------------------------------------------------------------------------------------
# Rendering
# ---------------------------------------------------------------------------------------
def test_rgb_array_frames():
    env = gym.make("FVSA-v0", field="sparse", render_mode="rgb_array")
    env.reset(seed=0)
    f0 = env.render()
    assert isinstance(f0, np.ndarray) and f0.dtype == np.uint8
    assert f0.ndim == 3 and f0.shape[2] == 3 and f0.shape[0] > 0 and f0.shape[1] > 0
    for _ in range(10):
        env.step(_zeros(env))
    f1 = env.render()
    assert f1.shape == f0.shape and f1.dtype == np.uint8
    assert not np.array_equal(f0, f1), "frames must change as the formation moves"


def test_render_without_mode_returns_none():
    env = FVSAEnv(field="sparse")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert env.render() is None


def test_human_render_with_agg_backend_returns_none():
    res = run_python(
        """
        import warnings
        warnings.simplefilter("error")
        import numpy as np
        import gymnasium as gym
        import fvsa_env
        env = gym.make("FVSA-v0", field="sparse", render_mode="human")
        env.reset(seed=0)
        assert env.render() is None
        for _ in range(3):
            env.step(np.zeros(env.action_space.shape, np.float32))
        assert env.render() is None
        env.close()
        import matplotlib
        print(matplotlib.get_backend().lower())
        """,
        env={"MPLBACKEND": "Agg"},
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "agg"


def test_the_no_display_note_is_for_a_person_not_for_checkers():
    # checkers render every mode, "human" included, as an API test: no note; a person who
    # steps a human-mode env is told once that no window will show
    res = run_python(
        """
        import sys
        import numpy as np
        import gymnasium as gym
        from gymnasium.utils.env_checker import check_env
        from pettingzoo.test import render_test
        import fvsa_env
        check_env(gym.make("FVSA-v0", field="sparse").unwrapped)
        render_test(lambda render_mode=None: fvsa_env.env(render_mode=render_mode))
        print("checked", file=sys.stderr, flush=True)
        env = gym.make("FVSA-v0", field="sparse", render_mode="human")
        env.reset(seed=0)
        for _ in range(3):
            env.step(np.zeros(env.action_space.shape, np.float32))
        env.close()
        """,
        env={"MPLBACKEND": "Agg"},
    )
    assert res.returncode == 0, res.stderr
    checking, _, human = res.stderr.partition("checked")
    assert "no display" not in checking, checking
    assert human.count("has no display to show frames on") == 1, human


def test_package_exports():
    assert callable(fvsa_env.parallel_env) and callable(fvsa_env.env)
    assert fvsa_env.Scenario is Scenario and fvsa_env.simulate is simulate


def test_numpy_integer_seeds_are_seeds():
    for seed in (np.int64(5), np.uint64(5), np.int32(5)):
        e, ref = gym.make("FVSA-v0"), gym.make("FVSA-v0")
        o, info = e.reset(seed=seed)
        o_ref, info_ref = ref.reset(seed=5)
        assert np.array_equal(o, o_ref) and info["episode_seed"] == info_ref["episode_seed"]
        v, v_ref = FVSAVectorEnv(num_envs=2), FVSAVectorEnv(num_envs=2)
        assert np.array_equal(v.reset(seed=seed)[0], v_ref.reset(seed=5)[0])
    with pytest.raises(ValueError, match="seed"):
        gym.make("FVSA-v0").reset(seed=np.int64(-1))


def test_vector_seeds_that_would_pass_2_64_are_refused():
    # sub-env i gets seed + i: a seed within num_envs - 1 of 2**64 - 1 would wrap to 0, 1, ...
    v = FVSAVectorEnv(num_envs=3)
    top = 2**64 - 1
    for seed in (top, top - 1):
        with pytest.raises(ValueError, match=f"seed: .*seed {seed} with num_envs 3") as info:
            v.reset(seed=seed)
        assert str(top - 2) in str(info.value)
    _, info = v.reset(seed=top - 2)
    assert info["episode_seed"].tolist() == [top - 2, top - 1, top]
    assert FVSAVectorEnv(num_envs=1).reset(seed=top)[1]["episode_seed"].tolist() == [top]


def test_env_dt_has_the_scenario_files_lower_bound(tmp_path):
    # the env's dt becomes its scenarios' sim.dt: it is refused where a scenario file's
    # sim.dt is, with the same message, instead of giving scenarios that load refuses
    duration = FVSAEnv().unwrapped.scenario.duration
    for dt in (1e-7, 2e-7):
        with pytest.raises(ValueError) as env_error:
            FVSAEnv(dt=dt)
        with pytest.raises(ValueError) as file_error:
            Scenario.random(0).replace(sim={"dt": dt, "duration": duration})
        assert str(env_error.value).startswith("dt: duration")
        assert str(env_error.value).removeprefix("dt") in str(file_error.value)
    with pytest.raises(ValueError, match=r"^dt: must be within \[1e-12, 1\] s, got 5e-324"):
        FVSAEnv(dt=5e-324)
    # the bound is the scenario's own: a longer fixed scenario has a higher one
    long = Scenario.random(0).replace(sim={"duration": 100.0})
    FVSAEnv(dt=4e-7)
    with pytest.raises(ValueError, match="dt: duration 100 s"):
        FVSAEnv(scenario=long, dt=4e-7)
    # just above the bound, the env's scenario saves and loads
    e = FVSAEnv(dt=3.1e-7)
    e.reset(seed=0)
    e.unwrapped.scenario.save(tmp_path / "s.toml")
    assert Scenario.load(tmp_path / "s.toml") == e.unwrapped.scenario
