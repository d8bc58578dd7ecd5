"""The generalist residual (one order-invariant policy for every formation) and the planner."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from fvsa_env import benchmark as ev  # noqa: E402
from fvsa_env import generalist as gen  # noqa: E402
from fvsa_env import planner as pl  # noqa: E402


def _obs(formation: str, field: str = "medium", n_envs: int = 3, **kw) -> np.ndarray:
    from fvsa_env.envs.vector import FVSAVectorEnv

    venv = FVSAVectorEnv(num_envs=n_envs, formation=formation, field=field, **kw)
    obs, _ = venv.reset(seed=1_000_000)
    for _ in range(5):
        obs, *_ = venv.step(np.zeros(venv.action_space.shape, np.float32))
    return obs


def _trained_net(seed: int = 0) -> gen.SetResidualNet:
    torch.manual_seed(seed)
    net = gen.SetResidualNet(4, 16)
    with torch.no_grad():  # a non-zero action head, so equivariance is not trivial
        net.actor[-1].weight.normal_()
        net.actor[-1].bias.normal_()
    return net


def test_network_is_order_equivariant_and_runs_on_any_slot_count():
    net = _trained_net()
    for formation in ("pentagon", "ring", "grid", "line"):
        obs = _obs(formation)
        x = torch.as_tensor(obs).reshape(obs.shape[0], -1, net.width)
        mean, value, mask = net(x)
        assert mean.shape == x.shape[:2] and value.shape == (x.shape[0],)
        assert torch.all(mask == 1)
        perm = torch.randperm(x.shape[1])
        mean_p, value_p, _ = net(x[:, perm])
        torch.testing.assert_close(mean_p, mean[:, perm], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(value_p, value, rtol=1e-5, atol=1e-6)
        assert mean.abs().max() > 1e-3  # the test can fail: outputs are not all zero


def test_padding_slots_change_nothing():
    net = _trained_net(1)
    obs = _obs("ring")
    policy = gen.policy_function(net)
    padded = np.zeros((obs.shape[0], obs.shape[1] + 4 * net.width), np.float32)
    padded[:, : obs.shape[1]] = obs
    a = policy(obs)
    b = policy(padded)
    np.testing.assert_allclose(b[:, : a.shape[1]], a, rtol=1e-5, atol=1e-6)
    assert np.all(b[:, a.shape[1] :] == 0)


def test_random_formation_inactive_slots_are_masked():
    obs = _obs("random", n_agents=12)
    blocks = obs.reshape(obs.shape[0], -1, gen.per_slot(4))
    assert (blocks[:, :, gen.ACTIVE] == 0).any()  # the hull leaves some slots inactive
    a = gen.policy_function(_trained_net(2))(obs)
    assert np.all(a[blocks[:, :, gen.ACTIVE] == 0] == 0)


def test_fresh_policy_is_the_analytic_law_and_trains():
    from stable_baselines3 import PPO

    specs = [
        (2, {"formation": "pentagon", "field": "medium"}),
        (1, {"formation": "ring", "field": "gap"}),
        (1, {"formation": "random", "field": "dense", "n_agents": 7}),
    ]
    venv = gen.MixedPresetVecEnv(specs, 8, seed=10**12, terminate_on_collision=True)
    assert venv.observation_space.shape == (8 * gen.per_slot(4),)
    assert venv.action_space.shape == (8,)
    model = PPO(gen.SetPolicy, venv, n_steps=16, batch_size=32, n_epochs=1, device="cpu", seed=0)
    obs = venv.reset()
    act, _ = model.predict(obs, deterministic=True)
    assert np.all(act == 0)  # zeroed action head: step 0 is the tuned analytic law
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(64)
    after = list(model.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))


def test_checkpoint_round_trip(tmp_path):
    from stable_baselines3 import PPO

    venv = gen.MixedPresetVecEnv([(2, {"formation": "wedge", "field": "sparse"})], 6, seed=5)
    model = PPO(gen.SetPolicy, venv, n_steps=8, batch_size=16, device="cpu", seed=0)
    with torch.no_grad():
        model.policy.net.actor[-1].bias.fill_(0.3)
    path = gen.save(model, tmp_path / "m", {"action_mode": "nu", "residual_scale": 10.0})
    policy, meta = gen.load_policy(path)
    assert meta["env_kwargs"]["residual_scale"] == 10.0 and gen.is_generalist(path)
    obs = venv.reset()
    expect, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(policy(obs), np.clip(expect, -1, 1), rtol=1e-5, atol=1e-6)


def _success(c: ev.Controller, formation: str, field: str, n: int) -> np.ndarray:
    seeds = range(ev.VALIDATION_SEEDS[0], ev.VALIDATION_SEEDS[0] + n)
    recs = ev.run_episodes(c, seeds, {"formation": formation, "field": field}, num_envs=n)
    return np.array([r["success"] for r in sorted(recs, key=lambda r: r["seed"])])


def test_planner_reads_the_field_and_its_path_clears_every_obstacle():
    from fvsa_env.envs.vector import FVSAVectorEnv

    venv = FVSAVectorEnv(num_envs=1, formation="ring", field="dense", **pl.ENV_KWARGS)
    obs, _ = venv.reset(seed=1_000_003)
    scn = venv.scenario(0)
    f = pl.read_field(obs[0])
    goals = np.asarray(scn.goals)
    centre = goals[scn.coleaders].mean(0)
    np.testing.assert_allclose(f["offsets"], goals[scn.coleaders] - centre, atol=1e-4)
    np.testing.assert_allclose(f["shift"], np.asarray(scn.start_positions)[0] - goals[0], atol=1e-4)
    obstacles = np.asarray(scn.obstacles)
    assert len(f["obstacles"]) == len(obstacles)
    for ox, oy, r in obstacles:  # told apart by their radius
        k = np.argmin(np.abs(f["obstacles"][:, 2] - r))
        np.testing.assert_allclose(
            f["obstacles"][k], [ox - centre[0], oy - centre[1], r], atol=1e-4
        )
    path = pl.plan(f)
    np.testing.assert_allclose(path[0], f["shift"])
    np.testing.assert_allclose(path[-1], 0.0)
    # every robot of the desired shape, moved along the path, keeps off every obstacle
    t = np.linspace(0, 1, 50)[:, None]
    along = np.vstack([a + t * (b - a) for a, b in zip(path[:-1], path[1:], strict=True)])
    for ox, oy, r in obstacles:
        for p in goals - centre:
            gap = np.hypot(*(along + p + centre - [ox, oy]).T) - r
            assert gap.min() > 0, (ox, oy, r)


@pytest.mark.parametrize("formation,field", [("pentagon", "dense"), ("grid", "gap")])
def test_planner_reaches_the_goal_without_contact(formation, field):
    c = ev.Controller("planner", dict(pl.ENV_KWARGS), pl.Planner())
    ok = _success(c, formation, field, 24)
    assert ok.mean() >= 0.9, ok.mean()


def test_preset_grid_pairs_the_fields_skips_what_does_not_fit_and_merges(tmp_path):
    from fvsa_env import preset_grid as pg

    a = pg.run_grid(["pentagon/medium", "ring/gap"], ["analytic", "learned-pentagon"], episodes=4)
    b = pg.run_grid(
        ["pentagon/medium", "ring/gap"], ["planner"], episodes=4, all_avoid_where_interior=False
    )
    ring = a["presets"]["ring/gap"]
    assert (
        "learned-pentagon" in ring["skipped"]
        and "trained on formation 'pentagon'" in ring["skipped"]["learned-pentagon"]
    )
    assert set(ring["controllers"]) == {"analytic", "all-avoid"}
    m = pg.merge([a, b])
    pent = m["presets"]["pentagon/medium"]
    assert set(pent["controllers"]) == {"analytic", "learned-pentagon", "planner"}
    assert {frozenset((t["a"], t["b"])) for t in pent["paired"]} == {
        frozenset(("analytic", "learned-pentagon")),
        frozenset(("analytic", "planner")),
    }
    # the merged test is the one a single run of both controllers gives
    both = pg.run_grid(["pentagon/medium"], ["analytic", "planner"], episodes=4)
    want = next(
        t for t in both["presets"]["pentagon/medium"]["paired"] if "planner" in (t["a"], t["b"])
    )
    got = next(t for t in pent["paired"] if "planner" in (t["a"], t["b"]))
    assert got == want
    assert len(pg.format_grid(m).splitlines()) == 2 + 3 + 3  # header, pentagon, ring rows
