"""The environment server (``fvsa_env.serve``, ``fvsa-env serve``) and its clients.

Everything talks to a server started here on the loopback address; every loop is bounded
in count and in time.

- dm_env_rpc's own compliance suite, all five classes, against one-environment and vector
  worlds;
- ``dm_env_adaptor``: dm_env episodes that equal the local episodes;
- the remote Gymnasium, vector and PettingZoo clients: the checkers of the local envs, and
  seeded episodes equal to the local ones bit for bit (observations, rewards, infos,
  metrics), down to ``make demo``'s first field;
- refused requests (settings, tensors, uids, order) name what is wrong, raise the local
  env's exception and leave the world as it was;
- 32 concurrent clients, each result equal to the same run alone;
- faults: a client killed mid-stream frees its world, a stopped or killed server gives the
  client a ``ConnectionError``; tokens, TLS, the idle limit, the CLI's signals.
"""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("dm_env_rpc")

import dm_env  # noqa: E402
import grpc  # noqa: E402
from dm_env_rpc.v1 import connection as dm_connection  # noqa: E402
from dm_env_rpc.v1 import dm_env_adaptor, dm_env_rpc_pb2, tensor_utils  # noqa: E402
from dm_env_rpc.v1 import error as dm_error  # noqa: E402
from dm_env_rpc.v1.compliance import (  # noqa: E402
    create_destroy_world,
    join_leave_world,
    reset,
    reset_world,
    step,
)

import fvsa_env  # noqa: E402
from fvsa_env import fvsa_v0  # noqa: E402
from fvsa_env.envs.single import FVSAEnv  # noqa: E402
from fvsa_env.envs.vector import FVSAVectorEnv  # noqa: E402
from fvsa_env.remote import RemoteEnv, RemoteParallelEnv, RemoteVectorEnv  # noqa: E402
from fvsa_env.remote._client import UID  # noqa: E402
from tests.helpers.common import ROOT  # noqa: E402

pack = tensor_utils.pack_tensor

_SERVER: fvsa_env.ServerHandle | None = None


def address() -> str:
    """The module's server (started on first use, on a free loopback port)."""
    global _SERVER
    if _SERVER is None or not _SERVER.running:
        _SERVER = fvsa_env.serve(port=0, max_worlds=256)
    return _SERVER.address


@pytest.fixture(scope="module", autouse=True)
def _stop_server():
    yield
    if _SERVER is not None:
        _SERVER.stop()


def wait_for(cond, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def connect(addr: str | None = None) -> tuple[grpc.Channel, dm_connection.Connection]:
    ch = grpc.insecure_channel(addr or address())
    grpc.channel_ready_future(ch).result(timeout=10)
    return ch, dm_connection.Connection(ch)


# ---------------------------------------------------------------------------------------
# dm_env_rpc's compliance suite
# ---------------------------------------------------------------------------------------
class _Connected:
    """A fresh stream per test."""

    world_settings: dict = {"field": pack("sparse")}

    def setUp(self):
        super().setUp()
        self._channel, self._connection = connect()

    def tearDown(self):
        super().tearDown()
        self._connection.close()
        self._channel.close()

    @property
    def connection(self):
        return self._connection


class _WithWorld(_Connected):
    def setUp(self):
        super().setUp()
        self._world = self._connection.send(
            dm_env_rpc_pb2.CreateWorldRequest(settings=self.world_settings)
        ).world_name

    def tearDown(self):
        try:
            self._connection.send(dm_env_rpc_pb2.LeaveWorldRequest())
            self._connection.send(dm_env_rpc_pb2.DestroyWorldRequest(world_name=self._world))
        finally:
            super().tearDown()

    @property
    def world_name(self):
        return self._world


class TestCreateDestroyWorld(_Connected, create_destroy_world.CreateDestroyWorld):
    @property
    def required_world_settings(self):
        return {}

    @property
    def invalid_world_settings(self):
        return {
            "fieldd": pack("sparse"),
            "dt": pack(-1.0),
            "num_envs": pack(np.int64(0)),
            "formation": pack("hexagon"),
            "scenario": pack("not = [toml"),
        }

    @property
    def has_multiple_world_support(self):
        return True


class TestJoinLeaveWorld(_WithWorld, join_leave_world.JoinLeaveWorld):
    @property
    def invalid_join_settings(self):
        return {"seed": pack(np.int64(1))}


class TestReset(_WithWorld, reset.Reset):
    def join_world(self):
        return self._connection.send(dm_env_rpc_pb2.JoinWorldRequest(world_name=self._world)).specs


class TestResetWorld(_WithWorld, reset_world.ResetWorld):
    pass


class TestStep(_WithWorld, step.Step):
    def setUp(self):
        super().setUp()
        self._specs = self._connection.send(
            dm_env_rpc_pb2.JoinWorldRequest(world_name=self._world)
        ).specs

    @property
    def specs(self):
        return self._specs


class TestStepVectorWorld(TestStep):
    world_settings = {"field": pack("sparse"), "num_envs": pack(np.int64(3))}


# ---------------------------------------------------------------------------------------
# dm_env: the adaptor gives the local episode
# ---------------------------------------------------------------------------------------
def test_dm_env_adaptor_episodes_equal_the_local_env():
    ch, conn = connect()
    env, world = dm_env_adaptor.create_and_join_world(
        conn,
        create_world_settings={
            "field": "medium",
            "seed": np.int64(2_000_000),
            "max_episode_steps": np.int64(40),
        },
        join_world_settings={},
    )
    local = FVSAEnv(field="medium")
    try:
        assert isinstance(env, dm_env.Environment)
        assert env.action_spec()["action"].shape == local.action_space.shape
        assert env.action_spec()["action"].minimum == -1.0
        rng = np.random.default_rng(0)
        for episode in range(2):
            ts = env.reset()
            obs, info = local.reset(seed=2_000_000 if episode == 0 else None)
            assert ts.step_type == dm_env.StepType.FIRST
            assert int(ts.observation["episode_seed"]) == info["episode_seed"]
            np.testing.assert_array_equal(ts.observation["observation"], obs)
            for k in range(40):
                a = rng.uniform(-1, 1, local.action_space.shape).astype(np.float32)
                ts = env.step({"action": a})
                obs, r, term, _, info = local.step(a)
                np.testing.assert_array_equal(ts.observation["observation"], obs)
                assert ts.reward == r
                assert bool(ts.observation["is_success"]) == info["is_success"]
                if term:
                    assert ts.step_type == dm_env.StepType.LAST and ts.discount == 0.0
                    break
                if k == 39:  # the time limit: INTERRUPTED, discount 1
                    assert ts.step_type == dm_env.StepType.LAST and ts.discount == 1.0
                else:
                    assert ts.step_type == dm_env.StepType.MID
    finally:
        env.close()
        conn.send(dm_env_rpc_pb2.DestroyWorldRequest(world_name=world))
        conn.close()
        ch.close()


# ---------------------------------------------------------------------------------------
# Remote clients: the checkers, and the local episodes bit for bit
# ---------------------------------------------------------------------------------------
def test_gym_make_with_server_passes_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("FVSA-v0", server=address(), field="sparse")
    try:
        assert isinstance(env.unwrapped, RemoteEnv)
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.slow
def test_remote_env_passes_sb3_check_env():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env

    env = RemoteEnv(address(), field="sparse")
    try:
        check_env(env, warn=False)
    finally:
        env.close()


def test_remote_parallel_env_passes_the_pettingzoo_tests():
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    env = RemoteParallelEnv(address(), field="sparse", max_cycles=30)
    try:
        parallel_api_test(env, num_cycles=40)
    finally:
        env.close()
    made: list = []

    def factory():
        made.append(RemoteParallelEnv(address(), field="sparse", max_cycles=20))
        return made[-1]

    try:
        parallel_seed_test(factory, num_cycles=20)
    finally:
        for e in made:
            e.close()


def _assert_same_info(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], dict):
            _assert_same_info(a[k], b[k])
        elif isinstance(a[k], np.ndarray):
            np.testing.assert_array_equal(a[k], b[k])
        else:
            assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), k


@pytest.mark.parametrize(
    "kwargs",
    [
        {"field": "medium"},
        {"formation": "ring", "n_agents": 8, "field": "dense", "action_mode": "accel"},
        {
            "formation": [[0, 0], [1, 0], [0.5, 1], [0.5, 0.3]],
            "field": {"preset": "sparse", "n_obstacles": 3},
        },
        {
            "field": "dense",
            "sensing_range": 3.0,
            "u_max": 4.0,
            "obs_noise_position": 0.05,
            "action_noise": 0.1,
            "disturbance_std": 0.5,
            "disturbance_hold": 0.2,
        },
    ],
)
@pytest.mark.parametrize("transport", ["native", "grpc"])
def test_remote_episode_equals_the_local_episode(kwargs, transport):
    remote = gym.make("FVSA-v0", server=address(), transport=transport, info_dicts=True, **kwargs)
    local = gym.make("FVSA-v0", info_dicts=True, **kwargs)
    try:
        rng = np.random.default_rng(5)
        for seed in (7, None):
            o1, i1 = remote.reset(seed=seed)
            o2, i2 = local.reset(seed=seed)
            np.testing.assert_array_equal(o1, o2)
            assert i1 == i2
            for _ in range(700):
                a = rng.uniform(-1.5, 1.5, local.action_space.shape).astype(np.float32)
                s1, s2 = remote.step(a), local.step(a)
                np.testing.assert_array_equal(s1[0], s2[0])
                assert s1[1:4] == s2[1:4]
                _assert_same_info(s1[4], s2[4])
                if s2[2] or s2[3]:
                    break
            assert remote.unwrapped.metrics() == local.unwrapped.metrics()
            assert remote.unwrapped.scenario == local.unwrapped.scenario
    finally:
        remote.close()
        local.close()


@pytest.mark.parametrize("transport", ["native", "grpc"])
def test_remote_step_refuses_what_the_local_step_refuses(transport):
    remote = RemoteEnv(address(), field="sparse", transport=transport)
    local = FVSAEnv(field="sparse")
    try:
        remote.reset(seed=3)
        local.reset(seed=3)
        n = local.action_space.shape[0]
        for bad in (np.nan, np.inf, -np.inf):
            a = np.zeros(n, np.float32)
            a[n - 1] = bad
            with pytest.raises(ValueError) as r:
                remote.step(a)
            with pytest.raises(ValueError) as lo:
                local.step(a)
            assert str(r.value) == str(lo.value)
            assert f"action[{n - 1}]" in str(r.value)
        # a step the server refuses (an action of the wrong size, past the env's own
        # check) raises its exception naming the tensor, and the episode goes on
        client = remote._client
        call = remote._calls[False]
        with pytest.raises(ValueError, match="action"):
            client.step_values(call, np.zeros(n + 1, np.float32))
        obs, *_ = remote.step(np.zeros(n, np.float32))
        lobs, *_ = local.step(np.zeros(n, np.float32))
        assert obs.dtype == np.float32 and obs.shape == lobs.shape
        np.testing.assert_array_equal(obs, lobs)
    finally:
        remote.close()
        local.close()


@pytest.mark.parametrize("transport", ["native", "grpc"])
def test_remote_vector_env_equals_the_native_batch(transport):
    kw = {"field": "medium", "info_dicts": True, "max_episode_steps": 30}
    remote = gym.make_vec("FVSA-v0", num_envs=4, server=address(), transport=transport, **kw)
    local = FVSAVectorEnv(num_envs=4, **kw)
    try:
        assert isinstance(remote, RemoteVectorEnv)
        assert remote.single_observation_space == local.single_observation_space
        o1, i1 = remote.reset(seed=100)
        o2, i2 = local.reset(seed=100)
        np.testing.assert_array_equal(o1, o2)
        _assert_same_info(i1, i2)
        rng = np.random.default_rng(1)
        ended = 0
        for _ in range(100):  # over three autoresets of every sub-env
            a = rng.uniform(-1, 1, local.action_space.shape).astype(np.float32)
            s1, s2 = remote.step(a), local.step(a)
            for x, y in zip(s1[:4], s2[:4], strict=True):
                np.testing.assert_array_equal(x, y)
            _assert_same_info(s1[4], s2[4])
            ended += int((s2[2] | s2[3]).sum())
        assert ended >= 12
        assert remote.scenario(2) == local.scenario(2)
    finally:
        remote.close()
        local.close()


def test_remote_parallel_env_equals_the_local_one():
    remote = RemoteParallelEnv(
        address(), formation="random", n_agents=6, field="sparse", max_cycles=50
    )
    local = fvsa_v0.parallel_env(formation="random", n_agents=6, field="sparse", max_cycles=50)
    try:
        assert remote.possible_agents == local.possible_agents
        rng = np.random.default_rng(2)
        for seed in (3, 4):
            o1, _ = remote.reset(seed=seed)
            o2, _ = local.reset(seed=seed)
            assert o1.keys() == o2.keys()
            for k in o1:
                np.testing.assert_array_equal(o1[k], o2[k])
            while local.agents:
                acts = {a: rng.uniform(-1, 1, (1,)).astype(np.float32) for a in local.agents}
                s1, s2 = remote.step(acts), local.step(acts)
                for x, y in zip(s1, s2, strict=True):
                    assert x.keys() == y.keys()
                for k in s1[0]:
                    np.testing.assert_array_equal(s1[0][k], s2[0][k])
                assert s1[1:4] == s2[1:4]
                np.testing.assert_array_equal(remote.state(), local.state())
                assert remote.active_agents == local.active_agents
    finally:
        remote.close()
        local.close()


def test_a_remote_run_reproduces_the_demo_first_field():
    from fvsa_env.benchmark.episodes import run_episodes
    from fvsa_env.benchmark.runner import EVALUATION_SEED
    from fvsa_env.controllers import resolve

    base = {"formation": "pentagon", "field": "medium"}
    for name in ("analytic", "learned"):
        c = resolve(name, "pentagon", "medium")
        local = run_episodes(c, [EVALUATION_SEED], base, num_envs=1)
        remote = run_episodes(c, [EVALUATION_SEED], base, num_envs=1, server=address())
        assert remote == local, name


# ---------------------------------------------------------------------------------------
# Refused requests
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs",
    [
        {"dt": -1.0},
        {"formation": "hexagon"},
        {"field": {"preset": "medium", "n_obstacles": -2}},
        {"reward_weights": {"progress": 1.0, "speed": 2.0}},
        {"k_obstacles": 99},
        {"action_mode": "torque"},
        {"n_agents": 1, "formation": "ring"},
        {"nu_gain": "high"},
        {"scenario": {"formation": {"shape": [[0, 0], [0, 0]]}}},
        {"fieldd": "medium"},
        {"sensing_range": -1.0},
        {"u_max": 0.0},
        {"disturbance_std": float("nan")},
    ],
)
def test_bad_settings_raise_what_gym_make_raises(kwargs):
    with pytest.raises(Exception) as local:
        gym.make("FVSA-v0", **kwargs)
    with pytest.raises(type(local.value)) as remote:
        gym.make("FVSA-v0", server=address(), **kwargs)
    # the same text, but the constructor's own name in Python's "unexpected keyword" line,
    # and gym.make's note of the keywords it was given, which include the server
    text = str(local.value).replace("FVSAEnv()", "RemoteEnv()")
    assert str(remote.value).replace(f"'server': '{address()}', ", "") == text


def _raw_world(**settings):
    ch, conn = connect()
    name = conn.send(
        dm_env_rpc_pb2.CreateWorldRequest(settings={k: pack(v) for k, v in settings.items()})
    ).world_name
    specs = conn.send(dm_env_rpc_pb2.JoinWorldRequest(world_name=name)).specs
    return ch, conn, name, specs


def _code(excinfo) -> int:
    return excinfo.value.code


def test_bad_requests_are_refused_with_the_field_named_and_change_nothing():
    ch, conn, name, specs = _raw_world(field="medium", seed=np.int64(9))
    local = FVSAEnv(field="medium")
    try:
        act = specs.actions[1]
        assert act.name == "action" and list(act.shape) == list(local.action_space.shape)
        conn.send(dm_env_rpc_pb2.StepRequest())  # the first step starts the episode
        local.reset(seed=9)
        n = local.action_space.shape[0]
        bad = {
            "wrong dtype": pack(np.zeros(n, np.float64)),
            "wrong shape": pack(np.zeros((n, 1), np.float32)),
            "too few values": pack(np.zeros(n - 1, np.float32)),
            "above the bound": pack(np.full(n, 1.5, np.float32)),
            "NaN": pack(np.full(n, np.nan, np.float32)),
            "a string": pack("left"),
        }
        for what, t in bad.items():
            with pytest.raises(dm_error.DmEnvRpcError) as e:
                conn.send(dm_env_rpc_pb2.StepRequest(actions={1: t}))
            assert _code(e) == 3, what  # INVALID_ARGUMENT
            assert "action" in e.value.message, what
        with pytest.raises(dm_error.DmEnvRpcError, match="uid 7"):
            conn.send(dm_env_rpc_pb2.StepRequest(actions={7: pack(np.zeros(n, np.float32))}))
        with pytest.raises(dm_error.DmEnvRpcError, match="uid 99"):
            conn.send(dm_env_rpc_pb2.StepRequest(requested_observations=[99]))
        # none of them stepped the world: the next good step is the local first step
        a = np.full(n, 0.25, np.float32)
        r = conn.send(
            dm_env_rpc_pb2.StepRequest(
                actions={1: pack(a)}, requested_observations=[UID["observation"]]
            )
        )
        np.testing.assert_array_equal(
            tensor_utils.unpack_tensor(r.observations[UID["observation"]]), local.step(a)[0]
        )
        # order: a second join, a join with settings, a destroy while joined
        with pytest.raises(dm_error.DmEnvRpcError) as e:
            conn.send(dm_env_rpc_pb2.JoinWorldRequest(world_name=name))
        assert _code(e) == 9  # FAILED_PRECONDITION
        with pytest.raises(dm_error.DmEnvRpcError) as e:
            conn.send(dm_env_rpc_pb2.DestroyWorldRequest(world_name=name))
        assert _code(e) == 9
        with pytest.raises(dm_error.DmEnvRpcError) as e:
            conn.send(dm_env_rpc_pb2.ResetRequest(settings={"sead": pack(np.int64(1))}))
        assert "'sead'" in e.value.message
    finally:
        conn.send(dm_env_rpc_pb2.LeaveWorldRequest())
        conn.send(dm_env_rpc_pb2.DestroyWorldRequest(world_name=name))
        conn.close()
        ch.close()


def test_requests_out_of_order_and_unknown_worlds():
    ch, conn = connect()
    try:
        for req in (
            dm_env_rpc_pb2.StepRequest(),
            dm_env_rpc_pb2.ResetRequest(),
        ):
            with pytest.raises(dm_error.DmEnvRpcError) as e:
                conn.send(req)
            assert _code(e) == 9 and "join a world first" in e.value.message
        for req in (
            dm_env_rpc_pb2.JoinWorldRequest(world_name="fvsa-nope"),
            dm_env_rpc_pb2.ResetWorldRequest(world_name="fvsa-nope"),
            dm_env_rpc_pb2.DestroyWorldRequest(world_name="fvsa-nope"),
        ):
            with pytest.raises(dm_error.DmEnvRpcError) as e:
                conn.send(req)
            assert _code(e) == 5 and "fvsa-nope" in e.value.message  # NOT_FOUND
        # a world joined by another stream cannot be joined
        ch2, conn2, name, _ = _raw_world()
        with pytest.raises(dm_error.DmEnvRpcError, match="joined by another stream"):
            conn.send(dm_env_rpc_pb2.JoinWorldRequest(world_name=name))
        conn2.close()
        ch2.close()
    finally:
        conn.close()
        ch.close()


def test_limits_of_the_server():
    with fvsa_env.serve(port=0, max_worlds=2, max_envs=8) as srv:
        ch, conn = connect(srv.address)
        conn.send(dm_env_rpc_pb2.CreateWorldRequest())
        conn.send(dm_env_rpc_pb2.CreateWorldRequest())
        with pytest.raises(dm_error.DmEnvRpcError, match="at most 2 worlds") as e:
            conn.send(dm_env_rpc_pb2.CreateWorldRequest())
        assert _code(e) == 8  # RESOURCE_EXHAUSTED
        ch.close()
        assert wait_for(lambda: srv.worlds() == 0)
        ch, conn = connect(srv.address)
        with pytest.raises(dm_error.DmEnvRpcError, match="at most 8 environments"):
            conn.send(dm_env_rpc_pb2.CreateWorldRequest(settings={"num_envs": pack(np.int64(9))}))
        ch.close()
    for bad in ({"host": "0.0.0.0"}, {"max_worlds": 0}, {"port": 70000}):
        with pytest.raises(ValueError, match=re.escape(next(iter(bad)))):
            fvsa_env.serve(**{"port": 0, **bad})


def test_a_message_too_large_closes_only_its_stream():
    with fvsa_env.serve(port=0, max_message_mb=1) as srv:
        keep = RemoteEnv(srv.address, field="sparse")
        keep.reset(seed=1)
        ch, conn = connect(srv.address)
        big = {"field": pack("x" * (2 << 20))}
        with pytest.raises(grpc.RpcError) as e:
            conn.send(dm_env_rpc_pb2.CreateWorldRequest(settings=big))
        assert e.value.code() == grpc.StatusCode.OUT_OF_RANGE
        assert "too large" in e.value.details()
        keep.step(np.zeros(keep.action_space.shape, np.float32))  # the other client goes on
        keep.close()
        ch.close()


# ---------------------------------------------------------------------------------------
# Concurrency
# ---------------------------------------------------------------------------------------
def _run(env, seed: int, steps: int) -> list:
    rng = np.random.default_rng(seed)
    out = []
    env.reset(seed=seed)
    for _ in range(steps):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, r, term, trunc, _ = env.step(a)
        out.append((obs.tobytes(), r))
        if term:
            env.reset()
    return out


@pytest.mark.slow
def test_32_concurrent_clients_each_get_the_run_alone():
    clients, steps = 32, 1000
    results: dict[int, list] = {}
    errors: list = []

    def work(i: int) -> None:
        try:
            env = RemoteEnv(address(), field="sparse")
            results[i] = _run(env, 50 + i, steps)
            env.close()
        except Exception as e:  # reported below with the client's number
            errors.append((i, e))

    threads = [threading.Thread(target=work, args=(i,), daemon=True) for i in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors, errors
    assert sorted(results) == list(range(clients))
    local = FVSAEnv(field="sparse")
    for i in range(clients):  # each equals the same run alone, in process
        assert results[i] == _run(local, 50 + i, steps), i
    assert wait_for(lambda: _SERVER.worlds() == 0)


# ---------------------------------------------------------------------------------------
# Faults
# ---------------------------------------------------------------------------------------
_CLIENT = """
import sys, numpy as np
from fvsa_env.remote import RemoteEnv
env = RemoteEnv(sys.argv[1], field="sparse")
env.reset(seed=1)
print("stepping", flush=True)
while True:
    obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
    if term:
        env.reset()
"""


@pytest.mark.slow
def test_a_client_killed_mid_stream_frees_its_world():
    with fvsa_env.serve(port=0) as srv:
        other = RemoteEnv(srv.address, field="sparse")
        ref = FVSAEnv(field="sparse")
        other.reset(seed=4)
        ref.reset(seed=4)
        p = subprocess.Popen(
            [sys.executable, "-c", _CLIENT, srv.address],
            stdout=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )
        try:
            assert p.stdout.readline().strip() == "stepping"
            assert srv.worlds() == 2
            p.kill()
            p.wait(timeout=10)
        finally:
            p.kill()
        assert wait_for(lambda: srv.worlds() == 1), srv.worlds()
        a = np.full(other.action_space.shape, 0.3, np.float32)
        for _ in range(20):  # the other client's world was not disturbed
            np.testing.assert_array_equal(other.step(a)[0], ref.step(a)[0])
        other.close()


@pytest.mark.parametrize("transport", ["native", "grpc"])
def test_a_server_stopped_mid_stream_gives_a_connection_error(transport):
    srv = fvsa_env.serve(port=0)
    env = RemoteEnv(srv.address, field="sparse", transport=transport)
    env.reset(seed=1)
    env.step(np.zeros(env.action_space.shape, np.float32))
    srv.stop()
    assert not srv.running
    with pytest.raises(ConnectionError, match="UNAVAILABLE"):
        env.step(np.zeros(env.action_space.shape, np.float32))
    env.close()  # closing after the server went away is quiet


def _serve_process(*args: str) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen(
        [sys.executable, "-m", "fvsa_env", "serve", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    line = p.stdout.readline()
    m = re.search(r"on (\S+?)( |;)", line)
    assert m, line + p.stderr.read()
    return p, m.group(1)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_the_cli_server_stops_cleanly_on_a_signal(sig):
    p, addr = _serve_process()
    try:
        env = RemoteEnv(addr, field="sparse")
        env.reset(seed=2)
        env.step(np.zeros(env.action_space.shape, np.float32))
        p.send_signal(sig)
        assert p.wait(timeout=20) == 0
        assert "stopped" in p.stdout.read()
        with pytest.raises(ConnectionError):
            env.step(np.zeros(env.action_space.shape, np.float32))
    finally:
        p.kill()


@pytest.mark.slow
def test_a_killed_server_gives_a_connection_error():
    p, addr = _serve_process()
    try:
        env = RemoteEnv(addr, field="sparse")
        env.reset(seed=2)
        p.kill()
        p.wait(timeout=10)
        with pytest.raises(ConnectionError):
            env.step(np.zeros(env.action_space.shape, np.float32))
        with pytest.raises(ConnectionError, match="no FVSA environment server"):
            RemoteEnv(addr, connect_timeout=0.5)
    finally:
        p.kill()


def test_an_idle_stream_is_closed_and_its_world_freed():
    with fvsa_env.serve(port=0, idle_timeout=0.5) as srv:
        env = RemoteEnv(srv.address, field="sparse")
        env.reset(seed=1)
        assert srv.worlds() == 1
        assert wait_for(lambda: srv.worlds() == 0, timeout=5)
        with pytest.raises(ConnectionError, match="DEADLINE_EXCEEDED"):
            env.step(np.zeros(env.action_space.shape, np.float32))


# ---------------------------------------------------------------------------------------
# Tokens and TLS
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("transport", ["native", "grpc"])
def test_a_token_is_checked_on_every_stream(transport):
    with fvsa_env.serve(port=0, token="s3cret") as srv:
        for token in (None, "wrong", "s3cret-and-more"):
            with pytest.raises(PermissionError, match="token"):
                RemoteEnv(srv.address, token=token, field="sparse", transport=transport)
        env = RemoteEnv(srv.address, token="s3cret", field="sparse", transport=transport)
        env.reset(seed=1)
        env.close()


def make_certificates(d) -> tuple:
    """A certificate authority and a server certificate for localhost signed by it (what
    a deployment has; rustls takes no self-signed certificate as a server's)."""
    ca_key, ca, key, csr, cert = (
        d / n for n in ("ca.key", "ca.pem", "key.pem", "srv.csr", "cert.pem")
    )
    ext = d / "ext.cnf"
    ext.write_text("basicConstraints=CA:FALSE\nsubjectAltName=DNS:localhost,IP:127.0.0.1\n")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    for cmd in (
        [
            "openssl",
            "req",
            "-x509",
            *ec,
            "-days",
            "1",
            "-subj",
            "/CN=fvsa test CA",
            "-keyout",
            ca_key,
            "-out",
            ca,
        ],
        ["openssl", "req", *ec, "-subj", "/CN=localhost", "-keyout", key, "-out", csr],
        [
            "openssl",
            "x509",
            "-req",
            "-in",
            csr,
            "-CA",
            ca,
            "-CAkey",
            ca_key,
            "-CAcreateserial",
            "-days",
            "1",
            "-extfile",
            ext,
            "-out",
            cert,
        ],
    ):
        subprocess.run([str(c) for c in cmd], check=True, capture_output=True)
    return ca, cert, key


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_tls_with_a_token(tmp_path):
    ca, cert, key = make_certificates(tmp_path)
    with fvsa_env.serve(port=0, token="t", tls_cert=cert, tls_key=key) as srv:
        addr = f"localhost:{srv.port}"
        local = FVSAEnv(field="sparse")
        for transport in ("native", "grpc"):
            env = RemoteEnv(addr, token="t", tls=ca, field="sparse", transport=transport)
            np.testing.assert_array_equal(env.reset(seed=3)[0], local.reset(seed=3)[0])
            env.close()
            with pytest.raises(ConnectionError):  # plain TCP to a TLS server
                RemoteEnv(addr, token="t", connect_timeout=1.0, transport=transport)
    with pytest.raises(FileNotFoundError, match="tls_cert"):
        fvsa_env.serve(port=0, tls_cert=tmp_path / "none.pem", tls_key=key)
    # the command line with the same options
    p, addr = _serve_process("--token", "t", "--tls-cert", str(cert), "--tls-key", str(key))
    try:
        env = RemoteEnv(f"localhost:{addr.rsplit(':', 1)[1]}", token="t", tls=ca, field="sparse")
        np.testing.assert_array_equal(env.reset(seed=3)[0], local.reset(seed=3)[0])
        env.close()
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=20) == 0
    finally:
        p.kill()


def test_docs_list_every_setting_and_observation():
    from fvsa_env import _core

    text = (ROOT / "docs" / "serve.md").read_text()
    for name in [*_core.env_defaults(), *_core.SERVE_WORLD_SETTINGS, *_core.SERVE_OBSERVATIONS]:
        assert f"`{name}`" in text, name


def test_serve_help_lists_every_option():
    r = subprocess.run(
        [sys.executable, "-m", "fvsa_env", "serve", "--help"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert r.returncode == 0
    for opt in (
        "--host",
        "--port",
        "--max-worlds",
        "--threads",
        "--token",
        "--tls-cert",
        "--tls-key",
        "--idle-timeout",
    ):
        assert opt in r.stdout, opt


def test_remote_clients_name_the_missing_server_keyword():
    with pytest.raises(TypeError, match="server"):
        RemoteVectorEnv(num_envs=2)
    with pytest.raises(ValueError, match="host:port"):
        RemoteEnv("localhost")
    env = textwrap.dedent(
        """
        import gymnasium as gym, fvsa_env
        gym.make("FVSA-v0", server="127.0.0.1:1", connect_timeout=0.2)
        """
    )
    r = subprocess.run(
        [sys.executable, "-c", env], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert r.returncode != 0 and "ConnectionError" in r.stderr


@pytest.mark.parametrize("shape", [(5,), (3, 4), (1,)])
def test_step_requests_assembled_from_bytes_are_the_protocol_message(shape):
    from dm_env_rpc.v1 import message_utils

    from fvsa_env.remote._client import StepCall, pack_f32

    a = np.random.default_rng(0).uniform(-1, 1, shape).astype(np.float32)
    for uids in ([], [1, 2, 13], [300]):
        want = dm_env_rpc_pb2.StepRequest(actions={1: pack_f32(a)}, requested_observations=uids)
        env_req, _ = message_utils.pack_environment_request(want)
        assert StepCall(uids, shape).request_bytes(a) == env_req.SerializeToString()
        bare, _ = message_utils.pack_environment_request(
            dm_env_rpc_pb2.StepRequest(requested_observations=uids)
        )
        assert StepCall(uids, shape).request_bytes(None) == bare.SerializeToString()
