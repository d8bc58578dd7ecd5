"""The model's options beyond the ideal robot: limited sensing (``sensing_range``), the
actuator limit (``u_max``), the seeded perturbations (observation and action noise, a
held disturbance force), the lidar observation and the per-episode randomization of the
masses, links and obstacle radii (``randomize_*``).

Each option is off by default (the default trajectories are the pinned ones of the other
tests); here each is checked for what it does when on, in every environment kind, and for
its errors.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import fvsa_env
from fvsa_env import Scenario, simulate
from fvsa_env.envs.single import FVSAEnv
from fvsa_env.envs.vector import FVSAVectorEnv
from tests.helpers.common import PENTAGON

#: A pentagon's path from (−12, −9) to the origin, with a strong ν so that an obstacle
#: bends it.
BASE = {
    "formation": {"shape": PENTAGON},
    "start": {"center": [-12.0, -9.0]},
    "goal": {"center": [0.0, 0.0]},
    "controller": {"nu_gain": 20.0},
    "sim": {"duration": 6.0},
}
#: An obstacle beside that path (about 2 m from the nearest agent at the closest).
BESIDE = {"center": [-3.0, -7.5], "radius": 1.0}


def _min_clearance(rollout, obstacle) -> float:
    """The least clearance of any agent from ``obstacle`` over the dense trajectory."""
    q = rollout.dense_positions
    d = np.linalg.norm(q - np.asarray(obstacle["center"]), axis=-1) - obstacle["radius"]
    return float(d.min())


def _scenario(obstacles, sensing=None) -> Scenario:
    d = {**BASE, "obstacles": obstacles}
    if sensing is not None:
        d["sensing"] = {"range": sensing}
    return Scenario.from_dict(d)


def _bits(a) -> bytes:
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def test_an_obstacle_beyond_the_range_changes_nothing_and_one_inside_it_does():
    free = simulate(_scenario([]), dense=True)
    reach = _min_clearance(free, BESIDE)
    assert 1.0 < reach < 5.0, reach
    # never within 0.95 of its closest approach: not sensed at any stage, the free path's bits
    beyond = simulate(_scenario([BESIDE], sensing=0.95 * reach))
    assert _bits(beyond.positions) == _bits(free.positions)
    assert _bits(beyond.velocities) == _bits(free.velocities)
    # sensed over part of the path: the path bends
    inside = simulate(_scenario([BESIDE], sensing=1.2 * reach))
    unlimited = simulate(_scenario([BESIDE]))
    assert np.abs(inside.positions - free.positions).max() > 1e-3
    # and it is sensed later than with no limit: a path between the two
    assert _bits(inside.positions) != _bits(unlimited.positions)
    # a range past every clearance the path has is the unlimited law, bit for bit
    far = simulate(_scenario([BESIDE], sensing=1e3))
    assert _bits(far.positions) == _bits(unlimited.positions)


def test_unsensed_obstacles_are_padding_in_the_observation():
    scn = _scenario([BESIDE])
    reach = _min_clearance(simulate(_scenario([]), dense=True), BESIDE)
    seen = FVSAEnv(scenario=scn, k_obstacles=2)
    blind = FVSAEnv(scenario=scn, k_obstacles=2, sensing_range=0.95 * reach)
    free = FVSAEnv(scenario=_scenario([]), k_obstacles=2)
    obs = [e.reset(seed=0)[0] for e in (seen, blind, free)]
    per, base = seen.obs_per_slot, 8
    for o in obs:
        assert o.shape == obs[0].shape
    # the unlimited env observes the obstacle in every slot's first block (present = 1)
    present = obs[0].reshape(-1, per)[:, base + 5]
    assert (present == 1.0).all()
    # the blind one sees what an env without the obstacle sees: padding, ν without it
    np.testing.assert_array_equal(obs[1], obs[2])
    for t in range(60):
        outs = [e.step(np.zeros(e.action_space.shape, np.float32)) for e in (blind, free)]
        np.testing.assert_array_equal(outs[0][0], outs[1][0], err_msg=f"step {t}")


def test_sensing_range_none_and_inf_are_the_default_bits():
    ref = FVSAEnv(field="dense")
    outs = [ref.reset(seed=5)[0]]
    for kw in ({"sensing_range": None}, {"sensing_range": math.inf}):
        e = FVSAEnv(**({"field": "dense"} | kw))
        o = e.reset(seed=5)[0]
        np.testing.assert_array_equal(o, outs[0])
    a = np.full(ref.action_space.shape, 0.3, dtype=np.float32)
    e = FVSAEnv(field="dense", sensing_range=math.inf)
    e.reset(seed=5)
    for _ in range(30):
        np.testing.assert_array_equal(ref.step(a)[0], e.step(a)[0])


def test_a_sensing_range_replaces_the_scenarios_own():
    scn = _scenario([BESIDE], sensing=0.5)
    e = FVSAEnv(scenario=scn, sensing_range=7.0)
    e.reset(seed=0)
    assert e.scenario.to_dict()["sensing"] == {"range": 7.0}
    # without the keyword the scenario's range stands
    e = FVSAEnv(scenario=scn)
    e.reset(seed=0)
    assert e.scenario.to_dict()["sensing"] == {"range": 0.5}
    # an unlimited range is not written
    assert "sensing" not in _scenario([BESIDE]).to_dict()


@pytest.mark.parametrize("bad", [-1.0, 0.0, float("nan"), -math.inf])
def test_bad_sensing_ranges_name_the_key_and_value(bad):
    with pytest.raises(ValueError, match=r"sensing_range: must be > 0.*got (-1|0|NaN|-inf)"):
        FVSAEnv(sensing_range=bad)
    with pytest.raises(ValueError, match=r"sensing\.range: must be > 0"):
        Scenario.from_dict({**BASE, "sensing": {"range": bad}})
    with pytest.raises(ValueError, match="sensing_range"):
        FVSAVectorEnv(2, sensing_range=bad)


def test_sensing_range_type_and_bound_errors():
    with pytest.raises(TypeError, match="sensing_range"):
        FVSAEnv(sensing_range="far")
    with pytest.raises(ValueError, match=r"sensing_range: must be within"):
        FVSAEnv(sensing_range=1e7)
    with pytest.raises(ValueError, match=r"sensing\.range: must be within"):
        Scenario.from_dict({**BASE, "sensing": {"range": 1e7}})
    with pytest.raises(ValueError, match=r"sensing\.rnage"):
        Scenario.from_dict({**BASE, "sensing": {"rnage": 1.0}})


def test_checkers_pass_with_limited_sensing():
    env = gym.make("FVSA-v0", field="dense", sensing_range=3.0)
    check_env(env.unwrapped, skip_render_check=True)
    par = fvsa_env.parallel_env(field="dense", sensing_range=3.0)
    parallel_api_test(par, num_cycles=30)


# ---------------------------------------------------------------------------- u_max


def test_u_max_bounds_every_robots_acceleration():
    """‖Δv‖ ≤ u_max·dt over every control step: the saturated acceleration integrated."""
    u_max, dt = 2.0, 0.05
    free = FVSAEnv(field="dense", action_mode="accel")
    lim = FVSAEnv(field="dense", action_mode="accel", u_max=u_max)
    free.reset(seed=4)
    lim.reset(seed=4)
    rng = np.random.default_rng(0)
    fastest = 0.0
    for t in range(100):
        a = rng.uniform(-1, 1, lim.action_space.shape).astype(np.float32)
        v0 = lim.velocities.copy()
        f0 = free.velocities.copy()
        lim.step(a)
        free.step(a)
        dv = np.linalg.norm(lim.velocities - v0, axis=1)
        assert (dv <= u_max * dt * (1 + 1e-4)).all(), (t, dv.max())
        fastest = max(fastest, float(np.linalg.norm(free.velocities - f0, axis=1).max()) / dt)
    # the same episode without the limit accelerates well past it
    assert fastest > 3 * u_max, fastest
    m = lim.metrics()
    # away from contacts (where the contact substeps keep stability, not accuracy)
    assert m["obstacle_contacts"] == 0
    assert 0.0 < m["saturated_fraction"] <= 1.0
    assert free.metrics()["saturated_fraction"] == 0.0


def test_saturated_fraction_is_1_when_always_saturated_and_0_when_never():
    # a tiny limit: some robot is saturated all along (the goal is 15 m away)
    e = FVSAEnv(field="sparse", u_max=1e-3)
    e.reset(seed=1)
    for _ in range(20):
        e.step(np.zeros(e.action_space.shape, np.float32))
    assert e.metrics()["saturated_fraction"] == pytest.approx(1.0, abs=1e-12)
    # a huge one: never
    e = FVSAEnv(field="sparse", u_max=1e8)
    e.reset(seed=1)
    for _ in range(20):
        e.step(np.zeros(e.action_space.shape, np.float32))
    assert e.metrics()["saturated_fraction"] == 0.0


def test_u_max_none_inf_and_huge_are_the_default_bits():
    ref = FVSAEnv(field="dense")
    ref.reset(seed=5)
    envs = [FVSAEnv(field="dense", u_max=u) for u in (None, math.inf)]
    for e in envs:
        e.reset(seed=5)
    a = np.full(ref.action_space.shape, 0.3, dtype=np.float32)
    for _ in range(30):
        o = ref.step(a)[0]
        for e in envs:
            np.testing.assert_array_equal(e.step(a)[0], o)
    np.testing.assert_array_equal(envs[0].positions, ref.positions)


@pytest.mark.parametrize("bad", [-1.0, 0.0, float("nan"), -math.inf])
def test_bad_u_max_names_the_key_and_value(bad):
    with pytest.raises(ValueError, match=r"u_max: must be > 0.*got (-1|0|NaN|-inf)"):
        FVSAEnv(u_max=bad)
    with pytest.raises(ValueError, match=r"actuator\.u_max: must be > 0"):
        Scenario.from_dict({**BASE, "actuator": {"u_max": bad}})
    with pytest.raises(ValueError, match="u_max"):
        FVSAVectorEnv(2, u_max=bad)


def test_u_max_type_and_bound_errors():
    with pytest.raises(TypeError, match="u_max"):
        FVSAEnv(u_max="fast")
    with pytest.raises(ValueError, match=r"u_max: must be within"):
        FVSAEnv(u_max=1e12)
    with pytest.raises(ValueError, match=r"actuator\.u_max: must be within"):
        Scenario.from_dict({**BASE, "actuator": {"u_max": 1e12}})


def test_a_saturated_scenario_round_trips_and_replays(tmp_path):
    s = _scenario([BESIDE], sensing=3.0).replace(actuator={"u_max": 2.5})
    d = s.to_dict()
    assert d["actuator"] == {"u_max": 2.5} and d["sensing"] == {"range": 3.0}
    for name in ("s.toml", "s.json"):
        s.save(tmp_path / name)
        t = Scenario.load(tmp_path / name)
        assert t.to_dict() == d
        assert _bits(simulate(t).positions) == _bits(simulate(s).positions)


def test_checkers_pass_with_saturation():
    env = gym.make("FVSA-v0", field="dense", u_max=3.0, action_mode="accel")
    check_env(env.unwrapped, skip_render_check=True)
    par = fvsa_env.parallel_env(field="dense", u_max=3.0, sensing_range=3.0)
    parallel_api_test(par, num_cycles=30)


# ---------------------------------------------------------------------------- perturbations

NOISY = {
    "obs_noise_position": 0.05,
    "obs_noise_velocity": 0.02,
    "action_noise": 0.2,
    "disturbance_std": 1.0,
    "disturbance_hold": 0.2,
    "actuator_noise": 0.5,
}


def _episode(seed: int, steps: int = 40, **kw) -> tuple[np.ndarray, np.ndarray]:
    """Observations and positions of ``steps`` steps of a fixed action from ``reset(seed)``."""
    e = FVSAEnv(**({"field": "dense"} | kw))
    obs = [e.reset(seed=seed)[0]]
    pos = [e.positions.copy()]
    a = np.full(e.action_space.shape, 0.2, dtype=np.float32)
    for _ in range(steps):
        obs.append(e.step(a)[0])
        pos.append(e.positions.copy())
    return np.array(obs), np.array(pos)


def test_perturbed_episodes_are_reproduced_by_their_seed_and_differ_across_seeds():
    a = _episode(7, **NOISY)
    b = _episode(7, **NOISY)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    # a fixed scenario: the seed changes the noise only
    scn = Scenario.random(7, field="dense")
    c = [_episode(s, scenario=scn, field=None, **NOISY) for s in (1, 2)]
    assert not np.array_equal(c[0][1], c[1][1])
    assert not np.array_equal(c[0][0][0], c[1][0][0])


def test_perturbations_at_zero_are_the_unperturbed_bits():
    zero = {k: 0.0 for k in NOISY}
    a, b = _episode(7), _episode(7, **zero)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize(
    "key",
    [
        "obs_noise_position",
        "obs_noise_velocity",
        "action_noise",
        "disturbance_std",
        "actuator_noise",
    ],
)
def test_each_perturbation_changes_the_episode_alone(key):
    base = _episode(7, steps=20)
    one = _episode(7, steps=20, **{key: NOISY[key]})
    if key.startswith("obs_noise"):
        # the observation only: under a fixed action the trajectory is unchanged
        np.testing.assert_array_equal(base[1], one[1])
        assert not np.array_equal(base[0], one[0])
    else:
        assert not np.array_equal(base[1], one[1])


def test_observation_noise_has_its_sigma():
    sigma = 0.5
    e = FVSAEnv(field="empty", obs_noise_position=sigma, k_obstacles=0)
    clean = FVSAEnv(field="empty", k_obstacles=0)
    d = []
    for seed in range(200):
        o = e.reset(seed=seed)[0]
        c = clean.reset(seed=seed)[0]
        # goal error feature: (q − C)/10 m, far inside the clip bound
        d.append((o[:2] - c[:2]) * 10.0)
    d = np.concatenate(d)
    assert abs(d.mean()) < 4 * sigma / math.sqrt(d.size)
    assert d.std() == pytest.approx(sigma, rel=0.1)


def test_a_disturbance_is_held_for_its_time():
    # nu mode, zero action; the held disturbance acts on every robot, interior ones too
    kw = {"field": "empty", "formation": "grid", "n_agents": 9, "disturbance_std": 2.0}
    held = FVSAEnv(**kw, disturbance_hold=0.5)  # 10 control steps
    each = FVSAEnv(**kw)  # a new draw every step
    for e in (held, each):
        e.reset(seed=3)
    a = np.zeros(held.action_space.shape, np.float32)
    free = FVSAEnv(field="empty", formation="grid", n_agents=9)
    free.reset(seed=3)
    pos = {"held": [], "each": [], "free": []}
    for _ in range(10):
        for k, e in (("held", held), ("each", each), ("free", free)):
            e.step(a)
            pos[k].append(e.positions.copy())
    # both move every robot off the undisturbed path, interior ones included
    for k in ("held", "each"):
        dev = np.linalg.norm(np.array(pos[k]) - np.array(pos["free"]), axis=2)
        assert (dev[-1] > 1e-4).all(), (k, dev[-1])
    # a disturbance held for 10 steps pushes further than 10 independent draws of the same σ
    dev_h = np.linalg.norm(pos["held"][-1] - pos["free"][-1], axis=1).mean()
    dev_e = np.linalg.norm(pos["each"][-1] - pos["free"][-1], axis=1).mean()
    assert dev_h > dev_e


def test_the_first_disturbance_is_held_for_its_whole_time():
    """A hold of 3 control steps and one of 10 draw the same first disturbance: the two
    episodes are the same bits for the first 3 steps, and part at the 4th, where the shorter
    hold draws its second disturbance."""
    kw = {"field": "empty", "formation": "grid", "n_agents": 9, "disturbance_std": 2.0}
    short, long = FVSAEnv(**kw, disturbance_hold=0.15), FVSAEnv(**kw, disturbance_hold=0.5)
    for e in (short, long):
        e.reset(seed=5)
    a = np.zeros(short.action_space.shape, np.float32)
    same = []
    for _ in range(4):
        for e in (short, long):
            e.step(a)
        same.append(np.array_equal(short.positions, long.positions))
    assert same == [True, True, True, False]


def test_actuator_noise_is_drawn_anew_every_control_step_on_every_robot():
    """Every robot, interior ones included, gets a new acceleration draw each control step."""
    kw = {"field": "empty", "formation": "grid", "n_agents": 9}
    free, noisy = FVSAEnv(**kw), FVSAEnv(**kw, actuator_noise=0.5)
    for e in (free, noisy):
        e.reset(seed=3)
    a = np.zeros(free.action_space.shape, np.float32)
    dv = []
    for _ in range(6):
        v0, w0 = free.velocities.copy(), noisy.velocities.copy()
        free.step(a)
        noisy.step(a)
        dv.append((noisy.velocities - w0) - (free.velocities - v0))
    dv = np.array(dv)  # (steps, agents, 2): the noise's own velocity change per step
    # every robot, interior ones included, and a new direction every step
    assert (np.linalg.norm(dv, axis=2) > 1e-4).all()
    cos = (
        (dv[1:] * dv[:-1]).sum(2) / np.linalg.norm(dv[1:], axis=2) / np.linalg.norm(dv[:-1], axis=2)
    )
    assert np.abs(cos).mean() < 0.9


@pytest.mark.parametrize("key", list(NOISY))
@pytest.mark.parametrize("bad", [-1.0, float("nan"), math.inf])
def test_bad_perturbations_name_the_key_and_value(key, bad):
    with pytest.raises(ValueError, match=rf"{key}: must be .*got (-1|NaN|inf)"):
        FVSAEnv(**{key: bad})
    with pytest.raises(ValueError, match=key):
        FVSAVectorEnv(2, **{key: bad})


def test_checkers_pass_with_perturbations():
    env = gym.make("FVSA-v0", field="dense", u_max=4.0, **NOISY)
    check_env(env.unwrapped, skip_render_check=True)
    par = fvsa_env.parallel_env(field="dense", **NOISY)
    parallel_api_test(par, num_cycles=30)


# ---------------------------------------------------------------------------- lidar


def _lidar_env(**kw) -> FVSAEnv:
    scn = Scenario.from_dict(
        {
            "formation": {"shape": [[0.0, 0.0], [1.0, 0.0]]},
            "start": {"positions": [[0.0, 0.0], [1.0, 0.0]]},
            "goal": {"center": [0.5, -8.0]},
            "obstacles": [{"center": [0.0, 3.0], "radius": 1.2}],
        }
    )
    return FVSAEnv(scenario=scn, observation="lidar", **kw)


def test_lidar_ranges_hit_the_circles():
    e = _lidar_env(lidar_rays=4, lidar_range=5.0)
    assert e.observation_space.shape == (2 * (8 + 4),)
    o = e.reset(seed=0)[0].reshape(2, 12)
    # robot 0 at the origin: the ray at 90° meets the circle of centre (0, 3), radius 1.2,
    # at 1.8 m; the others meet nothing (the other robot is no obstacle)
    np.testing.assert_allclose(o[0, 8:], [1.0, 1.8 / 5.0, 1.0, 1.0], rtol=1e-6)
    # robot 1 at (1, 0): the ray at 90° (x = 1) cuts it at y = 3 − √(1.2² − 1)
    hit = 3.0 - math.sqrt(1.2**2 - 1.0)
    np.testing.assert_allclose(o[1, 8:], [1.0, hit / 5.0, 1.0, 1.0], rtol=1e-6)
    # the other features are those of the nearest-obstacle observation
    near = FVSAEnv(scenario=e.scenario, k_obstacles=0)
    np.testing.assert_array_equal(near.reset(seed=0)[0].reshape(2, 8), o[:, :8])


def test_lidar_out_of_range_is_one_and_the_range_scales():
    far = _lidar_env(lidar_rays=8, lidar_range=1.5).reset(seed=0)[0].reshape(2, 16)
    assert (far[:, 8:] == 1.0).all()
    o = _lidar_env(lidar_rays=8, lidar_range=20.0).reset(seed=0)[0].reshape(2, 16)
    assert o[0, 8 + 2] == pytest.approx(1.8 / 20.0)


@pytest.mark.parametrize(
    ("kw", "key"),
    [
        ({"observation": "radar"}, "observation"),
        ({"observation": "lidar", "lidar_rays": 0}, "lidar_rays"),
        ({"observation": "lidar", "lidar_rays": 5000}, "lidar_rays"),
        ({"observation": "lidar", "lidar_range": -1.0}, "lidar_range"),
        ({"observation": "lidar", "lidar_range": float("nan")}, "lidar_range"),
    ],
)
def test_bad_lidar_settings_name_the_key(kw, key):
    with pytest.raises(ValueError, match=key):
        FVSAEnv(**kw)


def test_checkers_pass_with_the_lidar():
    env = gym.make("FVSA-v0", field="dense", observation="lidar", lidar_rays=12)
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (env.unwrapped.n_slots * (8 + 12),)
    par = fvsa_env.parallel_env(field="dense", observation="lidar", sensing_range=3.0)
    parallel_api_test(par, num_cycles=30)


# ---------------------------------------------------------------------------- randomization

RANDOMIZED = {"randomize_mass": 1.3, "randomize_spring": 1.3, "randomize_radius": 1.2}


def _drawn(seed: int, **kw) -> dict:
    """The scenario dict of the episode ``reset(seed)`` draws (dense field)."""
    e = FVSAEnv(**({"field": "dense"} | kw))
    e.reset(seed=seed)
    return e.scenario.to_dict()


def test_randomized_values_are_within_their_factors_and_differ_across_episodes():
    f_m, f_s, f_r = (RANDOMIZED[k] for k in RANDOMIZED)
    tol = 1 + 1e-12
    masses = []
    for seed in range(4):
        plain, d = _drawn(seed), _drawn(seed, **RANDOMIZED)
        m = np.asarray(d["formation"]["mass"])
        assert m.shape == (5,) and plain["formation"]["mass"] == 1.0
        assert ((m >= 1 / f_m / tol) & (m <= f_m * tol)).all(), m
        masses.append(m)
        for key, base in (("stiffness", 5500.0), ("damping", 12000.0)):
            links = d["formation"][key]
            for axis in ("x", "y"):
                v = np.asarray(links[axis])
                assert v.shape == (4,)
                assert ((v >= base / f_s / tol) & (v <= base * f_s * tol)).all(), (key, v)
            assert links["x"] != links["y"]  # each link of each chain drawn apart
        # the same field (centres, start, goal), each radius within its factor
        r0 = np.array([o["radius"] for o in plain["obstacles"]])
        r = np.array([o["radius"] for o in d["obstacles"]])
        assert [o["center"] for o in d["obstacles"]] == [o["center"] for o in plain["obstacles"]]
        assert d["start"] == plain["start"] and d["goal"] == plain["goal"]
        assert ((r >= r0 / f_r / tol) & (r <= r0 * f_r * tol)).all()
        assert not np.array_equal(r, r0)
    assert len({m.tobytes() for m in masses}) == 4
    # a streamed episode draws too
    e = FVSAEnv(field="dense", **RANDOMIZED)
    e.reset(seed=0)
    e.reset()
    assert e.scenario.to_dict()["formation"]["mass"] != _drawn(0, **RANDOMIZED)["formation"]["mass"]


def test_randomized_episodes_are_reproduced_by_their_seed_and_replayed_by_simulate():
    a = _episode(3, steps=30, **RANDOMIZED)
    b = _episode(3, steps=30, **RANDOMIZED)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert _drawn(3, **RANDOMIZED) == _drawn(3, **RANDOMIZED)
    # the engine integrates the drawn values: a zero-action episode is simulate() of the
    # episode's scenario, sample for sample
    e = FVSAEnv(field="dense", **RANDOMIZED)
    e.reset(seed=3)
    ref = simulate(e.scenario)
    zero = np.zeros(e.action_space.shape, np.float32)
    for t in range(1, 41):
        e.step(zero)
        np.testing.assert_array_equal(e.positions, ref.positions[t], err_msg=f"step {t}")
    assert not np.array_equal(
        ref.positions[:41], simulate(Scenario.random(3, field="dense")).positions[:41]
    )


def test_a_heavier_formation_responds_more_slowly():
    """From rest, the attract law's force is the same whatever the masses: the episode whose
    robots are heavier in total has moved its centre of mass less after a second."""
    scn = Scenario.from_dict({**BASE, "obstacles": []})
    e = FVSAEnv(scenario=scn, randomize_mass=2.0)
    moved = {}
    zero = np.zeros(e.action_space.shape, np.float32)
    for seed in range(8):
        e.reset(seed=seed)
        m = np.asarray(e.scenario.to_dict()["formation"]["mass"])
        c0 = (m[:, None] * e.positions).sum(0) / m.sum()
        for _ in range(20):
            e.step(zero)
        c1 = (m[:, None] * e.positions).sum(0) / m.sum()
        moved[m.sum()] = float(np.linalg.norm(c1 - c0))
    totals = sorted(moved)
    assert totals[-1] > totals[0] * 1.3  # the draws span a range of total masses
    d = [moved[t] for t in totals]
    assert all(x > y for x, y in zip(d, d[1:], strict=False)), d


def test_randomization_at_factor_one_is_the_default_bits():
    ones = {k: 1.0 for k in RANDOMIZED}
    a, b = _episode(7), _episode(7, **ones)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert _drawn(7, **ones) == _drawn(7)
    # a kind at 1 keeps its values; the others' draws do not depend on it
    only_mass = _drawn(7, randomize_mass=1.3)
    every = _drawn(7, **RANDOMIZED)
    assert only_mass["formation"]["mass"] == every["formation"]["mass"]
    assert only_mass["formation"]["stiffness"] == 5500.0
    assert only_mass["obstacles"] == _drawn(7)["obstacles"]


def test_a_grown_obstacle_never_covers_a_start_or_goal():
    """At the largest factor the radius of an obstacle is capped at half its clearance from
    the nearest start or goal position: every episode starts (no scenario error), with every
    robot outside every obstacle."""
    e = FVSAEnv(field="dense", randomize_radius=10.0)
    plain = FVSAEnv(field="dense")
    grew = 0
    for seed in range(10):
        e.reset(seed=seed)
        plain.reset(seed=seed)
        pts = np.vstack([e.scenario.start_positions, e.scenario.goals])
        obs, obs0 = e.scenario.obstacles, plain.scenario.obstacles  # (k, 3): x, y, r
        for o, o0 in zip(obs, obs0, strict=True):
            c = np.linalg.norm(pts - o[:2], axis=1).min() - o[2]
            c0 = np.linalg.norm(pts - o0[:2], axis=1).min() - o0[2]
            assert c >= 0.5 * c0 - 1e-9 and c > 0, (seed, c, c0)
            grew += o[2] > o0[2]
    assert grew > 0


@pytest.mark.parametrize("key", list(RANDOMIZED))
@pytest.mark.parametrize("bad", [0.5, 0.0, -1.0, float("nan"), math.inf, 11.0])
def test_bad_randomization_factors_name_the_key_and_value(key, bad):
    pattern = rf"{key}: must be a factor within \[1, 10\].*got (0.5|0|-1|NaN|inf|11)"
    with pytest.raises(ValueError, match=pattern):
        FVSAEnv(**{key: bad})
    with pytest.raises(ValueError, match=key):
        FVSAVectorEnv(2, **{key: bad})
    with pytest.raises(TypeError, match=key):
        FVSAEnv(**{key: "large"})


def test_checkers_pass_with_randomization():
    env = gym.make("FVSA-v0", field="dense", **RANDOMIZED)
    check_env(env.unwrapped, skip_render_check=True)
    par = fvsa_env.parallel_env(field="dense", **RANDOMIZED)
    parallel_api_test(par, num_cycles=30)
