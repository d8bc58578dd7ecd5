"""``ppo-dnu``: the Δν set-network residual (one order-invariant policy for every
formation), its SB3 training policy and its checkpoints."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from fvsa_env.controllers import ppo_dnu  # noqa: E402
from fvsa_env.controllers.setnet import ACTIVE, SetResidualNet  # noqa: E402
from fvsa_env.observation import per_slot  # noqa: E402
from fvsa_env.sb3 import MixedPresetVecEnv  # noqa: E402
from fvsa_env.training.ppo_dnu import SetPolicy, save  # noqa: E402


def _obs(formation: str, field: str = "medium", n_envs: int = 3, **kw) -> np.ndarray:
    from fvsa_env.envs.vector import FVSAVectorEnv

    venv = FVSAVectorEnv(num_envs=n_envs, formation=formation, field=field, **kw)
    obs, _ = venv.reset(seed=1_000_000)
    for _ in range(5):
        obs, *_ = venv.step(np.zeros(venv.action_space.shape, np.float32))
    return obs


def _trained_net(seed: int = 0) -> SetResidualNet:
    torch.manual_seed(seed)
    net = SetResidualNet(4, 16)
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
    policy = ppo_dnu.policy_function(net)
    padded = np.zeros((obs.shape[0], obs.shape[1] + 4 * net.width), np.float32)
    padded[:, : obs.shape[1]] = obs
    a = policy(obs)
    b = policy(padded)
    np.testing.assert_allclose(b[:, : a.shape[1]], a, rtol=1e-5, atol=1e-6)
    assert np.all(b[:, a.shape[1] :] == 0)


def test_random_formation_inactive_slots_are_masked():
    obs = _obs("random", n_agents=12)
    blocks = obs.reshape(obs.shape[0], -1, per_slot(4))
    assert (blocks[:, :, ACTIVE] == 0).any()  # the hull leaves some slots inactive
    a = ppo_dnu.policy_function(_trained_net(2))(obs)
    assert np.all(a[blocks[:, :, ACTIVE] == 0] == 0)


def test_fresh_policy_is_the_analytic_law_and_trains():
    from stable_baselines3 import PPO

    specs = [
        (2, {"formation": "pentagon", "field": "medium"}),
        (1, {"formation": "ring", "field": "gap"}),
        (1, {"formation": "random", "field": "dense", "n_agents": 7}),
    ]
    venv = MixedPresetVecEnv(specs, 8, seed=10**12, terminate_on_collision=True)
    assert venv.observation_space.shape == (8 * per_slot(4),)
    assert venv.action_space.shape == (8,)
    model = PPO(SetPolicy, venv, n_steps=16, batch_size=32, n_epochs=1, device="cpu", seed=0)
    obs = venv.reset()
    act, _ = model.predict(obs, deterministic=True)
    assert np.all(act == 0)  # zeroed action head: step 0 is the tuned analytic law
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(64)
    after = list(model.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))


def test_checkpoint_round_trip(tmp_path):
    from stable_baselines3 import PPO

    venv = MixedPresetVecEnv([(2, {"formation": "wedge", "field": "sparse"})], 6, seed=5)
    model = PPO(SetPolicy, venv, n_steps=8, batch_size=16, device="cpu", seed=0)
    with torch.no_grad():
        model.policy.net.actor[-1].bias.fill_(0.3)
    path = save(model, tmp_path / "m", {"action_mode": "nu", "residual_scale": 10.0})
    c = ppo_dnu.load("mine", path, {"nu_gain": 5.0})
    assert c.meta["env_kwargs"]["residual_scale"] == 10.0 and ppo_dnu.is_ppo_dnu(path)
    assert c.env_kwargs == {"nu_gain": 5.0, "action_mode": "nu", "residual_scale": 10.0}
    policy = c.policy
    assert policy is not None
    obs = venv.reset()
    expect, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(policy(obs), np.clip(expect, -1, 1), rtol=1e-5, atol=1e-6)


def test_ppo_dnu_checkpoint_runs_under_its_name_and_learned(tmp_path):
    """A saved checkpoint resolves as ``ppo-dnu=PATH`` and ``learned=PATH`` (told by its
    sidecar) on any formation, on that preset's tuned law."""
    from stable_baselines3 import PPO

    from fvsa_env.benchmark import run_episodes
    from fvsa_env.controllers import resolve
    from fvsa_env.gains import tuned_gains

    venv = MixedPresetVecEnv([(2, {"formation": "wedge", "field": "sparse"})], 6, seed=5)
    model = PPO(SetPolicy, venv, n_steps=8, batch_size=16, device="cpu", seed=0)
    path = save(model, tmp_path / "m", {"action_mode": "nu", "residual_scale": 10.0})
    for name in (f"ppo-dnu={path}", f"learned={path}"):
        c = resolve(name, "ring", "gap")
        assert c.env_kwargs["nu_gain"] == tuned_gains("ring", "gap")["nu_gain"]
        assert "ppo-dnu" in c.description
        recs = run_episodes(c, range(2_000_000, 2_000_002), {"formation": "ring", "field": "gap"})
        assert len(recs) == 2
