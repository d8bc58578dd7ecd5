"""``student-waypoint``, the planner's student: its expert, the action it builds, its
network and its checkpoints, and the shipped one."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fvsa_env import _core  # noqa: E402
from fvsa_env import benchmark as ev  # noqa: E402
from fvsa_env.controllers import planner as pl  # noqa: E402
from fvsa_env.controllers import student as st  # noqa: E402
from fvsa_env.envs.vector import FVSAVectorEnv  # noqa: E402
from fvsa_env.observation import per_slot, slot_feature, slot_index  # noqa: E402

ACTIVE = slot_index("active")


def _venv(formation: str, field: str, k: int, n: int = 3, **kw) -> FVSAVectorEnv:
    return FVSAVectorEnv(num_envs=n, formation=formation, field=field, **{**st.env_kwargs(k), **kw})


def _net(seed: int = 0, k: int = 4) -> st.WaypointNet:
    torch.manual_seed(seed)
    net = st.WaypointNet(k, 16)
    with torch.no_grad():  # outputs of the order of the targets', so the tests can fail
        net.head[-1].weight.normal_(std=0.5)
        net.head[-1].bias.normal_(std=0.5)
    return net


def test_observation_scales_are_the_engines():
    """The student rebuilds e_j from its observation: the scale must be the engine's."""
    import gymnasium as gym

    env = gym.make("FVSA-v0", formation="grid", field="medium", **st.env_kwargs(4))
    obs, _ = env.reset(seed=1_000_000)
    u = env.unwrapped
    for _ in range(3):
        obs, *_ = env.step(np.full(env.action_space.shape, 0.1, np.float32))
    blocks = obs.reshape(-1, per_slot(4))
    agents = np.asarray(u.slot_agents)
    e = (np.asarray(u.positions) - np.asarray(u.goals))[agents]
    ge, vel = slot_feature("goal_error"), slot_feature("velocity")
    np.testing.assert_allclose(blocks[:, ge] * _core.OBS_SCALES["length"], e, rtol=1e-6, atol=1e-5)
    v = np.asarray(u.velocities)[agents]
    np.testing.assert_allclose(blocks[:, vel] * _core.OBS_SCALES["speed"], v, rtol=1e-6, atol=1e-5)
    assert np.abs(v).max() > 1e-3


@pytest.mark.parametrize("formation,field", [("pentagon", "medium"), ("grid", "dense")])
def test_fewer_observed_obstacles_are_the_first_blocks_of_more(formation, field):
    """An observation of k obstacles is the first blocks of one of more, state by state, so
    the student (k = 4) sees what any env of the planner's law with more obstacles sees."""
    a, b = _venv(formation, field, 12), _venv(formation, field, 4)
    oa, _ = a.reset(seed=1_000_003)
    ob, _ = b.reset(seed=1_000_003)
    rng = np.random.default_rng(0)
    for _ in range(40):
        sl = oa.reshape(len(oa), -1, per_slot(12))[..., : per_slot(4)]
        np.testing.assert_array_equal(sl.reshape(len(oa), -1), ob)
        act = rng.uniform(-0.05, 0.05, a.action_space.shape).astype(np.float32)
        oa, *_ = a.step(act)
        ob, *_ = b.step(act)


def test_exact_targets_give_the_experts_waypoint_law():
    """residual(targets(d, ḋ)) is (bα d + (b + α) ḋ) / scale outside the dead bands."""
    obs = _venv("ring", "gap", 4).reset(seed=1_000_001)[0]
    x = obs.reshape(len(obs), -1, per_slot(4))
    rng = np.random.default_rng(1)
    d = rng.uniform(-5, 5, (len(x), 2))
    d[np.hypot(*d.T) < 1.0] = 2.0
    v = rng.uniform(-1.5, 1.5, (len(x), 2))
    v[np.hypot(*v.T) < 0.3] = 1.0
    got = st.residual(x, st.targets(x, d, v)).reshape(len(x), -1, 2)
    want = (st.K_P * d + st.K_D * v) / pl.RESIDUAL_SCALE
    active = x[..., ACTIVE] > 0.5
    np.testing.assert_allclose(
        got[active], np.repeat(want, x.shape[1], 0).reshape(*x.shape[:2], 2)[active], atol=1e-6
    )
    # in the dead bands the residual is exactly 0: the attract law alone converges exactly
    zero = st.residual(x, st.targets(x, np.full((len(x), 2), 0.05), np.full((len(x), 2), 0.1)))
    assert np.all(zero == 0)


@pytest.mark.slow
@pytest.mark.parametrize("formation,field", [("pentagon", "medium"), ("ring", "dense")])
def test_the_expert_reaches_the_goal_without_contact(formation, field):
    """The expert the student imitates is as good as the planner on validation fields."""
    v = FVSAVectorEnv(num_envs=8, formation=formation, field=field, **pl.ENV_KWARGS)
    obs, _ = v.reset(seed=ev.VALIDATION_SEEDS[0])
    ex = st.Expert()
    ex.reset(None, [v.scenario(i) for i in range(8)])
    live, ok = np.ones(8, bool), np.zeros(8, bool)
    while live.any():
        full = obs.reshape(8, -1, per_slot(pl.K_OBSTACLES))
        obs, _r, term, trunc, info = v.step(st.residual(full, st.targets(full, *ex(obs))))
        end = (term | trunc) & live
        ok[end] = np.asarray(info["is_success"])[end]
        live &= ~end
    assert ok.mean() >= 7 / 8


def test_network_is_order_equivariant_masks_padding_and_round_trips(tmp_path):
    net = _net()
    for formation in ("pentagon", "ring", "line"):
        obs = _venv(formation, "medium", 4).reset(seed=1_000_000)[0]
        x = torch.as_tensor(obs).reshape(len(obs), -1, net.width)
        out, mask = net(x)
        assert out.shape == (*x.shape[:2], 4) and out.abs().max() > 1e-3
        perm = torch.randperm(x.shape[1])
        torch.testing.assert_close(net(x[:, perm])[0], out[:, perm], rtol=1e-5, atol=1e-6)
    pol = st.policy_function(net)
    padded = np.zeros((len(obs), obs.shape[1] + 3 * net.width), np.float32)
    padded[:, : obs.shape[1]] = obs
    a, b = pol(obs), pol(padded)
    np.testing.assert_allclose(b[:, : a.shape[1]], a, rtol=1e-5, atol=1e-6)
    assert np.all(b[:, a.shape[1] :] == 0)
    path = st.save(net, tmp_path / "s", seed=3)
    assert st.is_student(path) and not st.is_student(tmp_path / "nothing.pt")
    c2 = st.load("s", path)
    assert c2.meta["env_kwargs"] == st.env_kwargs(4) and c2.meta["seed"] == 3
    assert c2.policy is not None
    np.testing.assert_array_equal(c2.policy(obs), a)
    c = ev.resolve(f"learned={path}", "grid", "gap")
    assert c.env_kwargs["action_mode"] == "accel" and c.env_kwargs["avoid"] == "none"
    r = ev.run_episodes(c, range(2_000_000, 2_000_002), {"formation": "grid", "field": "gap"})
    assert len(r) == 2
    with pytest.raises(ValueError, match="features per co-leader slot"):
        net(torch.zeros(1, 3, net.width + 1))


@pytest.mark.slow
def test_shipped_student_beats_the_tuned_law_on_validation_fields_of_several_presets():
    """A regression test of the shipped result, on validation fields the checkpoint was not
    chosen on (never the evaluation seeds): one formation of every kind and every field,
    each preset on its own tuned analytic law, paired."""
    from fvsa_env.benchmark.summary import mcnemar_test

    if not ev.SHIPPED_STUDENT_WAYPOINT.exists():
        pytest.fail(f"the shipped student {ev.SHIPPED_STUDENT_WAYPOINT} is missing")
    ours: list[bool] = []
    theirs: list[bool] = []
    for formation, field in (
        ("pentagon", "medium"),
        ("wedge", "dense"),
        ("ring", "gap"),
        ("random", "sparse"),
        ("line", "medium"),
    ):
        r = ev.evaluate(
            ["analytic", "learned"],
            episodes=32,
            seed=ev.VALIDATION_SEEDS[0] + 500,
            field=field,
            formation=formation,
            num_envs=32,
            progress=False,
        )
        a, b = r["controllers"]["analytic"], r["controllers"]["learned"]
        assert b["success_rate"] > a["success_rate"], (formation, field, a, b)
        (p,) = r["paired"]
        by_seed = {
            n: {e["seed"]: e["success"] for e in r["episodes"] if e["controller"] == n}
            for n in ("analytic", "learned")
        }
        seeds = sorted(by_seed["analytic"])
        theirs += [by_seed["analytic"][s] for s in seeds]
        ours += [by_seed["learned"][s] for s in seeds]
    t = mcnemar_test(theirs, ours)
    assert t["b01"] > 3 * t["b10"] and t["p_value"] < 1e-6, t
