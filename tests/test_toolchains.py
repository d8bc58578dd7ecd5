"""The environments in other RL toolchains: flat infos, a fixed agent set, TorchRL, SuperSuit.

TorchRL and SuperSuit are in the ``test`` extra (``make build`` installs them), so these
tests run for real.
"""

from __future__ import annotations

import numbers
import warnings

import gymnasium as gym
import numpy as np
import pytest

import fvsa_env
from fvsa_env.envs.single import REWARD_TERMS, FVSAEnv
from fvsa_env.envs.vector import FVSAVectorEnv
from fvsa_env.sb3 import SB3VecEnv
from tests.helpers.common import OBS_PER_SLOT, obs_shape

FORMATIONS = {
    "pentagon": {"field": "sparse"},
    "grid9": {"field": "sparse", "formation": "grid", "n_agents": 9},
    "line3": {"field": "sparse", "formation": "line", "n_agents": 3},
    "random6": {"field": "sparse", "formation": "random", "n_agents": 6},
}


def _flat(info: dict) -> None:
    for k, v in info.items():
        assert isinstance(v, (bool, np.bool_, numbers.Number, np.ndarray)), (k, type(v))
        if isinstance(v, np.ndarray):
            assert v.dtype.kind in "biuf", (k, v.dtype)


# ---------------------------------------------------------------------------------------
# infos and keyword errors
# ---------------------------------------------------------------------------------------
def test_single_env_infos_are_flat_and_the_dicts_are_opt_in():
    env = gym.make("FVSA-v0", field="sparse", max_episode_steps=30)
    _, info = env.reset(seed=3)
    _flat(info)
    assert set(info) == {"episode_seed"}
    rich = gym.make("FVSA-v0", field="sparse", max_episode_steps=30, info_dicts=True)
    rich.reset(seed=3)
    a = np.full(env.action_space.shape, 0.3, np.float32)
    for _ in range(30):
        *_, info = env.step(a)
        *_, rinfo = rich.step(a)
        _flat(info)
        assert set(info) == {"is_success", "collided", "episode_collided", "contacts_so_far"}
        # the nested dicts: with info_dicts=True, or from the env at any time
        assert rinfo["reward_terms"] == env.unwrapped.reward_terms()
        assert set(env.unwrapped.reward_terms()) == set(REWARD_TERMS)
    assert env.unwrapped.metrics() == rinfo.get("metrics", rich.unwrapped.metrics())
    env.reset(seed=4)
    assert all(v == 0.0 for v in env.unwrapped.reward_terms().values())


def test_vector_and_sb3_infos_are_flat_by_default():
    v = FVSAVectorEnv(num_envs=2, field="sparse", max_episode_steps=5)
    v.reset(seed=0)
    for _ in range(6):
        *_, info = v.step(np.zeros(v.action_space.shape, np.float32))
        _flat(info)
        assert set(info) == {
            "is_success",
            "_is_success",
            "collided",
            "_collided",
            "episode_collided",
            "_episode_collided",
            "contacts_so_far",
            "_contacts_so_far",
        }
    terms = v.reward_terms()
    assert set(terms) == set(REWARD_TERMS) and all(x.shape == (2,) for x in terms.values())
    s = SB3VecEnv(2, field="sparse", max_episode_steps=5, seed=0)
    s.reset()
    for _ in range(5):
        *_, infos = s.step(np.zeros((2, 5), np.float32))
    for info in infos:
        assert "reward_terms" not in info and "metrics" not in info
        assert set(info["episode"]) == {"r", "l", "t"}


@pytest.mark.parametrize(
    "make",
    [
        lambda **k: FVSAEnv(**k),
        lambda **k: gym.make("FVSA-v0", **k),
        lambda **k: FVSAVectorEnv(num_envs=2, **k),
        lambda **k: SB3VecEnv(2, **k),
        lambda **k: fvsa_env.parallel_env(**k),
    ],
    ids=["FVSAEnv", "gym.make", "FVSAVectorEnv", "SB3VecEnv", "parallel_env"],
)
def test_unknown_keyword_is_a_type_error_in_pythons_wording(make):
    with pytest.raises(TypeError, match=r"got an unexpected keyword argument 'frameskip'"):
        make(frameskip=4)
    with pytest.raises(TypeError, match="info_dicts"):
        make(info_dicts="yes")


# ---------------------------------------------------------------------------------------
# a fixed agent set
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(FORMATIONS))
def test_agent_set_is_fixed_over_the_env_life(name):
    env = fvsa_env.parallel_env(max_cycles=15, **FORMATIONS[name])
    possible = list(env.possible_agents)
    rng = np.random.default_rng(0)
    for seed in range(12):
        obs, infos = env.reset(seed=seed)
        assert env.agents == possible == env.possible_agents
        assert set(obs) == set(infos) == set(possible)
        keys = {a: set(i) for a, i in infos.items()}
        while env.agents:
            acts = {a: rng.uniform(-1, 1, (1,)).astype(np.float32) for a in env.agents}
            obs, _, term, trunc, infos = env.step(acts)
            assert set(obs) == set(possible)
            for a, i in infos.items():
                _flat(i)
                assert set(i) == keys[a], "the same info keys at reset and at every step"
            if any(term.values()) or any(trunc.values()):
                assert all(term.values()) or all(trunc.values())
    assert env.possible_agents == possible


# ---------------------------------------------------------------------------------------
# SuperSuit
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["pentagon", "random6"])
def test_supersuit_vectorizes_every_formation(name):
    ss = pytest.importorskip("supersuit")  # in the test extra: installed by `make build`
    par = fvsa_env.parallel_env(max_cycles=20, **FORMATIONS[name])
    n_agents = len(par.possible_agents)
    v = ss.pettingzoo_env_to_vec_env_v1(par)
    v = ss.concat_vec_envs_v1(v, 2, num_cpus=0, base_class="gymnasium")
    assert v.num_envs == 2 * n_agents
    obs, _ = v.reset(seed=0)
    assert obs.shape == (2 * n_agents, par.observation_space(par.possible_agents[0]).shape[0])
    ends = 0
    for _ in range(45):
        obs, rew, term, trunc, _ = v.step(np.zeros((v.num_envs, 1), np.float32))
        assert obs.shape[0] == rew.shape[0] == v.num_envs
        assert np.isfinite(obs).all() and np.isfinite(rew).all()
        ends += int(np.sum(term | trunc))
    assert ends >= 2 * 2 * n_agents, "both copies ended (and reset) at least twice"


# ---------------------------------------------------------------------------------------
# TorchRL
# ---------------------------------------------------------------------------------------
def test_torchrl_gymenv_rolls_out():
    pytest.importorskip("torchrl")
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv("fvsa_env:FVSA-v0", field="sparse")  # TorchRL passes frameskip first
    check_env_specs(env)
    td = env.rollout(25)
    assert td["observation"].shape == (25, *obs_shape(field="sparse"))
    assert td["next", "reward"].shape == (25, 1)


@pytest.mark.parametrize("name", ["pentagon", "random6"])
def test_torchrl_pettingzoo_wrapper_rolls_out(name):
    pytest.importorskip("torchrl")
    from torchrl.envs import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        env = PettingZooWrapper(fvsa_env.parallel_env(max_cycles=20, **FORMATIONS[name]))
    check_env_specs(env)
    td = env.rollout(50, break_when_any_done=False)  # crosses two episode ends
    group = env.group_map["coleader"]
    assert td["coleader", "observation"].shape == (50, len(group), OBS_PER_SLOT)
    info = td["next", "coleader", "info"]
    assert set(info.keys()) == {
        "is_success",
        "collided",
        "episode_collided",
        "contacts_so_far",
        "active",
    }
    if name == "random6":
        # inactive agents are masked: their observation is the padding block
        active = info["active"].bool()
        obs = td["next", "coleader", "observation"]
        assert (~active).any()
        assert (obs[~active] == 0).all() and (obs[active][:, 7] == 1).all()


# ---------------------------------------------------------------------------------------
# BenchMARL (examples/benchmarl_task.py)
# ---------------------------------------------------------------------------------------
def test_benchmarl_task_example_trains(tmp_path, import_script):
    pytest.importorskip("benchmarl")  # in the test extra: installed by `make build`
    from pathlib import Path

    # importable by name: BenchMARL pickles the task class into its experiment folder
    mod = import_script("examples/benchmarl_task.py")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        exp = mod.make_experiment(
            100, "mappo", tmp_path, formation="random", n_agents=6, max_cycles=50
        )
        assert exp.group_map == {"coleader": [f"coleader_{i}" for i in range(6)]}
        exp.run()
    assert exp.total_frames == 100 and exp.n_iters_performed == 1
    logs = list(Path(exp.folder_name).rglob("*.csv"))
    assert logs, "BenchMARL wrote its CSV logs"
