"""Ray: a head node on 127.0.0.1 started and stopped here, RLlib PPO on ``fvsa_multi``,
``evaluate --ray`` equal to the local run, and the RLlib envs' own contracts."""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fvsa_env.benchmark.ray_eval import LOOPBACK_ENV

# Every Ray process of these tests (the head, the local instances, the CLI's) on 127.0.0.1.
os.environ[LOOPBACK_ENV] = "0"
# Ray runs with token authentication by default and `ray start --head` refuses to start
# without a token; every process of these tests (head, drivers, the CLI) shares this one,
# as the nodes and drivers of a real cluster share theirs, and none is written to ~/.ray.
os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))

import ray  # noqa: E402
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner
from ray.rllib.utils.pre_checks.env import check_multiagent_environments

import fvsa_env
import fvsa_env.rllib as fr
from fvsa_env import benchmark as ev
from fvsa_env.__main__ import main
from fvsa_env.envs.vector import FVSAVectorEnv
from tests.helpers.common import EPISODE_STEPS, run_cli

RAY = Path(sys.executable).parent / "ray"

#: the whole file is of the slow tier (it starts Ray, or builds and installs the wheel)
pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def head(tmp_path_factory):
    """A 2-CPU Ray head on 127.0.0.1 (``ray start --head --block``), stopped by its handle."""
    port = _free_port()
    log = tmp_path_factory.mktemp("ray") / "head.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [
                str(RAY),
                "start",
                "--head",
                "--block",
                "--node-ip-address=127.0.0.1",
                f"--port={port}",
                "--num-cpus=2",
                "--include-dashboard=false",
                "--disable-usage-stats",
                f"--object-store-memory={256 * 2**20}",
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    address = f"127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while "Ray runtime started" not in log.read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"ray start --head did not come up:\n{log.read_text()}")
        time.sleep(0.2)
    assert "Local node IP: 127.0.0.1" in log.read_text()
    yield address
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


EVAL = ["--field", "sparse", "--num-envs", "8", "--seed", "2000000", "--no-progress"]


def test_evaluate_ray_on_a_running_cluster_equals_the_local_run(head, tmp_path):
    # 20 fields in waves of 8: the last wave is padded, as in the local run; the learned
    # policy sees the same batches, so its records are bit-identical too.
    controllers = "analytic,mine=learned,analytic[nu_gain=40]"
    local = ev.evaluate(
        controllers, episodes=20, seed=2_000_000, field="sparse", num_envs=8, progress=False
    )
    ev.write_json(local, tmp_path / "local.json")
    out = tmp_path / "ray.json"
    r = run_cli("evaluate", "--controllers", controllers, "--episodes", "20", *EVAL,
                "--ray", head, "--json", out)  # fmt: skip
    assert r.returncode == 0, r.stderr
    got = json.loads(out.read_text())
    want = json.loads((tmp_path / "local.json").read_text())
    assert got == want  # the JSON holds no timing: the same file, byte for byte
    assert out.read_bytes() == (tmp_path / "local.json").read_bytes()


def test_evaluate_ray_local_starts_and_stops_its_own_instance(tmp_path):
    out = tmp_path / "ray.json"
    r = run_cli("evaluate", "--controllers", "no-avoid", "--episodes", "6", *EVAL,
                "--ray", "local", "--ray-cpus", "1", "--json", out)  # fmt: skip
    assert r.returncode == 0, r.stderr
    local = ev.evaluate(
        ["no-avoid"], episodes=6, seed=2_000_000, field="sparse", num_envs=8, progress=False
    )
    ev.write_json(local, tmp_path / "local.json")
    want = json.loads((tmp_path / "local.json").read_text())
    assert json.loads(out.read_text()) == want


def test_evaluate_ray_bad_arguments_fail_cleanly(capsys):
    args = ["evaluate", "--controllers", "analytic", "--episodes", "2", "--no-progress"]
    assert main([*args, "--ray", "auto", "--ray-cpus", "2"]) == 2
    assert "--ray-cpus: only for --ray local" in capsys.readouterr().err
    assert main([*args, "--ray", "nohost"]) == 2
    assert "--ray: expected local, auto or host:port, got 'nohost'" in capsys.readouterr().err
    assert main([*args, "--ray", "local", "--ray-cpus", "0"]) == 2
    assert "--ray-cpus: must be an int >= 1, got 0" in capsys.readouterr().err
    assert not ray.is_initialized()


def test_one_ppo_iteration_on_fvsa_multi_on_the_cluster(head):
    ray.init(address=head, log_to_driver=False)
    try:
        assert [n["NodeManagerAddress"] for n in ray.nodes()] == ["127.0.0.1"]
        fr.register()
        config = (
            PPOConfig()
            .environment("fvsa_multi", env_config={"field": "sparse", "max_episode_steps": 60})
            .multi_agent(policies={"shared"}, policy_mapping_fn=lambda aid, *a, **k: "shared")
            .env_runners(num_env_runners=1, num_envs_per_env_runner=2, rollout_fragment_length=60)
            .training(train_batch_size_per_learner=240, minibatch_size=120, num_epochs=1)
            .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[16, 16]))
            .debugging(seed=0)
        )
        algo = config.build_algo()
        try:
            before = {k: v.copy() for k, v in algo.get_module("shared").get_state().items()}
            result = algo.train()
            after = algo.get_module("shared").get_state()
            runners = algo.env_runner_group
            assert runners.num_remote_env_runners() == 1
            agents = runners.foreach_env_runner(
                lambda er: sorted(er.env.envs[0].unwrapped.possible_agents),
                local_env_runner=False,
            )[0]
        finally:
            algo.stop()
    finally:
        ray.shutdown()
    assert agents == [f"coleader_{i}" for i in range(5)]
    assert result["env_runners"]["num_env_steps_sampled"] >= 240
    learner = result["learners"]["shared"]
    assert np.isfinite(learner["total_loss"]) and learner["num_module_steps_trained"] > 0
    assert any(not np.array_equal(before[k], after[k]) for k in before), "no weight changed"


# ----------------------------------------------------------------- the envs themselves

KW = {"field": "sparse"}


def test_multi_agent_env_passes_rllibs_checker_and_names_the_coleaders():
    env = fr.make_multi(KW)
    check_multiagent_environments(env)
    obs, infos = env.reset(seed=3)
    assert sorted(obs) == sorted(env.agents) == sorted(env.possible_agents)
    assert env.possible_agents == [f"coleader_{i}" for i in env.slot_agents if i >= 0]
    for a, o in obs.items():
        assert env.observation_spaces[a].contains(o)
        assert infos[a]["episode_seed"] == 3


def test_multi_agent_env_equals_the_pettingzoo_env_step_for_step():
    env = fr.make_multi(KW)
    pz = fvsa_env.parallel_env(**KW)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=11)
    pobs, _ = pz.reset(seed=11)
    for _ in range(EPISODE_STEPS):
        assert sorted(obs) == sorted(pobs)
        for a in obs:
            np.testing.assert_array_equal(obs[a], pobs[a])
        acts = {a: rng.uniform(-1, 1, 1).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, info = env.step(acts)
        pobs, prew, pterm, ptrunc, pinfo = pz.step(acts)
        assert rew == prew
        if term["__all__"] or trunc["__all__"]:
            assert all(pterm.values()) == term["__all__"]
            assert all(ptrunc.values()) == trunc["__all__"]
            assert env.agents == [] and set(info) == set(obs)
            assert all(info[a]["is_success"] == pinfo[a]["is_success"] for a in info)
            break
    else:
        pytest.fail(f"episode did not end in {EPISODE_STEPS} steps")


def test_multi_agent_env_seeds_truncation_and_bad_actions():
    a, b = fr.make_multi({**KW, "max_episode_steps": 5}), fr.make_multi(KW)
    oa, _ = a.reset(seed=7)
    ob, _ = b.reset(seed=7)
    assert all(np.array_equal(oa[k], ob[k]) for k in oa)
    for _ in range(5):
        _o, _r, term, trunc, _i = a.step({})
    assert trunc["__all__"] and not term["__all__"] and a.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        a.step({})
    agent = b.agents[0]
    with pytest.raises(ValueError, match="unknown agent 'robot_9'"):
        b.step({"robot_9": np.zeros(1, np.float32)})
    with pytest.raises(ValueError, match=rf"actions\['{agent}'\]: expected shape \(1,\)"):
        b.step({agent: np.zeros(3, np.float32)})
    with pytest.raises(ValueError, match=rf"actions\['{agent}'\]\[0\]: must be finite"):
        b.step({agent: np.array([np.nan], np.float32)})
    # actions are checked as every other env checks them: real numbers only, clipped
    for bad in ("0.5", None, np.array([1 + 1j]), [0.5j]):
        with pytest.raises(TypeError, match=rf"actions\['{agent}'\]"):
            b.step({agent: bad})
    c = fr.make_multi(KW)
    c.reset(seed=7)
    big, one = b.step({agent: np.array([1e300])}), c.step({agent: np.ones(1, np.float32)})
    assert all(np.array_equal(big[0][k], one[0][k]) for k in one[0])
    with pytest.raises(ValueError, match="max_episode_steps"):
        fr.make_multi({"max_episode_steps": 0})


def test_single_agent_runner_steps_the_native_batch_like_sync_envs():
    fr.register()
    first = {}
    for mode in ("vector_entry_point", "sync"):
        config = (
            PPOConfig()
            .environment("FVSA-v0", env_config={**KW, "max_episode_steps": 50})
            .env_runners(num_env_runners=0, num_envs_per_env_runner=3, gym_env_vectorize_mode=mode)
            .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[8]))
            .debugging(seed=5)
        )
        runner = SingleAgentEnvRunner(config=config)
        try:
            if mode == "vector_entry_point":
                assert isinstance(runner.env.unwrapped, FVSAVectorEnv)
            eps = runner.sample(num_timesteps=200, random_actions=True)
            assert sum(len(e) for e in eps) >= 200
            assert any(e.is_truncated for e in eps)  # the 50-step limit
            first[mode] = sorted(tuple(e.get_observations(0)[:4]) for e in eps if e.t_started == 0)
        finally:
            runner.stop()
    assert len(first["sync"]) >= 3 and first["vector_entry_point"] == first["sync"]


def test_random_formation_agents_are_each_episodes_coleaders():
    kw = {"field": "sparse", "formation": "random", "n_agents": 7}
    env, pz = fr.make_multi(kw), fvsa_env.parallel_env(**kw)
    assert env.possible_agents == pz.possible_agents == [f"coleader_{i}" for i in range(7)]
    seen = set()
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        pobs, _ = pz.reset(seed=seed)
        assert env.agents == pz.active_agents
        assert env.agents == [f"coleader_{i}" for i in sorted(env.slot_agents) if i >= 0]
        for a in env.agents:
            np.testing.assert_array_equal(obs[a], pobs[a])
        seen.add(tuple(env.agents))
    assert len(seen) > 1  # the hull, and so the agents, change with the field
