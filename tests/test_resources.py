"""Memory, time and interrupts: a request too large for the memory is a ``MemoryError``
naming the field before the work starts (under an address-space limit too), a batch's memory
estimate matches the memory it takes, Ctrl-C stops a long call within a fraction of a second
with a ``KeyboardInterrupt``, and packed shapes, oversized inputs and fields with no room for
their obstacles are refused at once naming the reason."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from fvsa_env import Scenario, _core

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(code: str, limit_gib: float | None = None, timeout: float = 120.0):
    """Run `code` in a fresh interpreter (under an address-space limit of `limit_gib`)."""
    pre = ""
    if limit_gib is not None:
        b = int(limit_gib * 2**30)
        pre = f"import resource\nresource.setrlimit(resource.RLIMIT_AS, ({b}, {b}))\n"
    return subprocess.run(
        [sys.executable, "-c", pre + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def _grid(n: int, spacing: float) -> list[list[float]]:
    w = int(np.ceil(np.sqrt(n)))
    return [[(i % w) * spacing, (i // w) * spacing] for i in range(n)]


# -- memory ------------------------------------------------------------------------------


TRACE_CASE = """
    import signal, time
    import numpy as np
    from fvsa_env import Scenario, simulate
    n = 1024
    shape = [[float(i % 32), float(i // 32)] for i in range(n)]
    s = Scenario.from_dict({"formation": {"shape": shape},
                            "sim": {"duration": 0.05, "dt": 0.05, "max_substep": 0.05 / 1e6}})
    # a Ctrl-C after 3 s, from the kernel (the env's step holds the GIL: no thread of this
    # process could send it)
    signal.signal(signal.SIGALRM, signal.default_int_handler)
    signal.setitimer(signal.ITIMER_REAL, 3.0)
    t = time.perf_counter()
    try:
        CALL
        print("ok")
    except MemoryError as e:
        print("MemoryError", round(time.perf_counter() - t, 3), e)
    except KeyboardInterrupt:
        # this process's own peak (ru_maxrss would keep the forking test runner's across exec)
        hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM:")][0]
        print("KeyboardInterrupt", round(time.perf_counter() - t, 3), int(hwm.split()[1]) // 1024)
"""

ENV_STEP = (
    "import gymnasium as gym, fvsa_env; e = gym.make('FVSA-v0', scenario=s, dt=0.05);"
    " e.reset(seed=0); e.step(np.zeros(e.action_space.shape, np.float32))"
)


@pytest.mark.parametrize("call", ["simulate(s)", ENV_STEP])
def test_a_control_step_of_a_million_substeps_runs_in_bounded_memory(call):
    # 1e6 substeps of 1024 agents: a 32 GB trace if the control step were kept whole (under
    # a 4 GiB address space this aborted in Trace::push, rc 134); taken in chunks of
    # 4 MiB, it runs until interrupted, its memory that of the model
    r = _run(TRACE_CASE.replace("CALL", call), limit_gib=4)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("KeyboardInterrupt"), r.stdout + r.stderr[-2000:]
    _, took, rss_mb = r.stdout.split()
    assert float(took) < 5.0, r.stdout
    assert float(rss_mb) < 400, r.stdout


def test_a_dense_output_larger_than_the_memory_is_a_memory_error_before_the_step():
    # the dense output keeps every substep: 1e6 substeps of 1024 agents do not fit
    r = _run(TRACE_CASE.replace("CALL", "simulate(s, dense=True)"), limit_gib=4)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("MemoryError"), r.stdout + r.stderr[-2000:]
    assert "simulate:" in r.stdout, r.stdout
    assert float(r.stdout.split()[1]) < 2.0, r.stdout


def test_a_batch_too_large_for_the_address_space_is_refused_before_it_is_built():
    r = _run(
        """
        from fvsa_env.envs.vector import FVSAVectorEnv
        try:
            FVSAVectorEnv(num_envs=200_000)
            print("built")
        except MemoryError as e:
            print("MemoryError", e)
        """,
        limit_gib=2,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("MemoryError") and "num_envs=200000" in r.stdout, r.stdout


RSS_CASE = """
    import json, os, sys
    import numpy as np
    from fvsa_env.envs.vector import FVSAVectorEnv
    def rss():
        return int(open("/proc/self/statm").read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    N, steps, kw = %d, %d, %s
    w = FVSAVectorEnv(num_envs=2, **kw)
    w.reset(seed=0)
    w.step(np.zeros(w.action_space.shape, np.float32))
    del w
    r0 = rss()
    env = FVSAVectorEnv(num_envs=N, **kw)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, np.float32)
    peak = rss()
    for _ in range(steps):
        out = env.step(a)
        peak = max(peak, rss())
    # the estimate counts the replay log of a whole episode (8 bytes per action value and
    # step with the room of its doubling); these steps wrote only part of it
    unwritten = 8 * env.single_action_space.shape[0] * (env.max_episode_steps - steps) * N
    print(json.dumps({"grown": peak - r0, "estimate": env._core.memory_estimate() - unwritten}))
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    "num_envs, steps, kwargs, high",
    [
        (4000, 20, {}, 1.3),
        (16000, 20, {}, 1.3),
        (100, 20, {"formation": {"preset": "ring", "n": 400}, "field": "empty"}, 1.3),
        # a known undercount: in a dense field the control steps near obstacles take hundreds
        # of substeps, and the traces of the environments stepping at once grow past the
        # kept size the estimate counts (measured: 180 MB grown against 82 MB estimated)
        (400, 20, {"formation": {"preset": "grid", "n": 100}, "field": "dense"}, 3.0),
    ],
)
def test_the_batch_memory_estimate_matches_the_resident_memory(num_envs, steps, kwargs, high):
    r = _run(RSS_CASE % (num_envs, steps, repr(kwargs)), timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    ratio = got["grown"] / got["estimate"]
    # the estimate counts each trace at the room it keeps between steps, which an env fills
    # only when a control step takes that many substeps; at the default pair and tolerance
    # most take 3-6 (measured: 0.69 of the estimate for the 4000 and 16000 envs)
    assert 0.6 <= ratio <= high, got


# -- interrupts --------------------------------------------------------------------------


INTERRUPT_CASE = """
    import sys, time
    import numpy as np
    from fvsa_env import Scenario, simulate
    # two agents, a million substeps per control step: each control step takes seconds
    s = Scenario.from_dict({"formation": {"shape": [[0, 0], [1, 0]]},
                            "sim": {"duration": 20.0, "dt": 0.05, "max_substep": 0.05 / 1e6}})
    print("ready", flush=True)
    t = None
    try:
        %s
        print("finished")
    except KeyboardInterrupt:
        print("interrupted", flush=True)
"""

INTERRUPT_CALLS = {
    "simulate": "simulate(s)",
    "single env": (
        "import gymnasium as gym, fvsa_env\n"
        "        e = gym.make('FVSA-v0', scenario=s)\n"
        "        e.reset(seed=0)\n"
        "        while True: e.step(np.zeros(e.action_space.shape, np.float32))"
    ),
    "vector env, two threads": (
        "from fvsa_env.envs.vector import FVSAVectorEnv\n"
        "        e = FVSAVectorEnv(num_envs=4, threads=2, scenario=s)\n"
        "        e.reset(seed=0)\n"
        "        while True: e.step(np.zeros(e.action_space.shape, np.float32))"
    ),
}


@pytest.mark.parametrize("call", list(INTERRUPT_CALLS))
def test_ctrl_c_stops_a_long_call_within_a_second(call):
    p = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(INTERRUPT_CASE % INTERRUPT_CALLS[call])],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert p.stdout is not None
        assert p.stdout.readline().strip() == "ready"
        time.sleep(1.5)  # well inside the first control step
        t = time.perf_counter()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
        took = time.perf_counter() - t
    finally:
        p.kill()
    assert "PanicException" not in err and "panicked" not in err, err[-2000:]
    assert p.returncode == 0, (p.returncode, err[-2000:])
    assert out.strip() == "interrupted", (out, err[-2000:])
    assert took < 1.0, took


def test_ctrl_c_during_the_first_call_of_a_process_is_a_keyboard_interrupt():
    # NumPy's C API is loaded when the extension is imported, so an interrupt inside the
    # first call that returns an array is no panic inside rust-numpy
    r = _run(
        """
        import signal, os
        import fvsa_env._core as core
        from fvsa_env import Scenario, simulate
        s = Scenario.from_dict({"formation": {"shape": [[0, 0], [1, 0]]}})
        try:
            os.kill(os.getpid(), signal.SIGINT)  # pending when the call starts (or raised first)
            simulate(s)
            print("finished")
        except KeyboardInterrupt:
            print("interrupted")
        """
    )
    assert "PanicException" not in r.stderr, r.stderr[-2000:]
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() in ("interrupted", "finished"), r.stdout


# -- packed shapes and oversized inputs -----------------------------------------------------


@pytest.mark.parametrize("n, spacing", [(2000, 1e-6), (8000, 1e-6), (100_000, 1e-3)])
def test_a_shape_packed_within_the_contact_distance_is_refused_at_once(n, spacing):
    shape = _grid(n, spacing)
    t = time.perf_counter()
    with pytest.raises(ValueError) as e:
        Scenario.from_dict({"formation": {"shape": shape}})
    took = time.perf_counter() - t
    assert str(e.value).startswith("formation.shape:") and "contact_distance" in str(e.value)
    assert took < 10.0, took  # the whole 1e5-row conversion and validation, O(n): 4 s here


@pytest.mark.parametrize("n", [2000, 8000])
def test_a_packed_shape_with_a_contact_distance_below_its_spacing_runs_in_linear_time(n):
    s = Scenario.from_dict(
        {
            "formation": {"shape": _grid(n, 1e-6)},
            "sim": {"duration": 0.5, "contact_distance": 0.0},
        }
    )
    t = time.perf_counter()
    r = _core.simulate(s._core, None, None, False)
    assert np.isfinite(r["positions"]).all()
    assert time.perf_counter() - t < 5.0  # 8000 agents: 0.4 s here (was > 200 s at cd 0.1)


def test_start_positions_packed_within_the_contact_distance_are_refused():
    n = 400
    with pytest.raises(ValueError, match=r"^start\.positions:.*contact_distance"):
        Scenario.from_dict(
            {
                "formation": {"shape": _grid(n, 1.0)},
                "start": {"positions": _grid(n, 1e-4)},
            }
        )


def test_a_few_agents_in_contact_are_still_a_valid_scenario():
    # a pentagon scaled to millimetres: its 10 pairs are in contact, a bounded number
    s = Scenario.from_dict({"formation": {"shape": (np.asarray(_grid(5, 1.0)) * 1e-3).tolist()}})
    assert s.n == 5


@pytest.mark.parametrize("fmt", ["dict", "json", "toml", "toml-tables"])
def test_an_oversized_shape_is_refused_before_its_rows_are_read(fmt):
    shape = _grid(300_000, 1.0)
    d = {"formation": {"shape": shape}}
    if fmt == "json":
        text = json.dumps(d)
    elif fmt == "toml":
        text = "[formation]\nshape = [\n" + ",\n".join(f"  [{x}, {y}]" for x, y in shape) + "\n]\n"
    else:
        text = "".join(f"[[formation.shape]]\nx = {x}\ny = {y}\n" for x, y in shape)
    t = time.perf_counter()
    with pytest.raises(ValueError) as e:
        if fmt == "dict":
            Scenario.from_dict(d)
        else:
            _core.CoreScenario.from_text(text, fmt.split("-")[0])
    took = time.perf_counter() - t
    assert "100000" in str(e.value), str(e.value)
    assert took <= 0.5, took


# -- random fields -----------------------------------------------------------------------


def test_a_field_with_no_room_for_its_obstacles_warns_naming_why():
    with pytest.warns(UserWarning) as w:
        s = Scenario.random(0, formation={"preset": "random", "n": 2000}, field="medium")
    assert len(s.obstacles) == 0
    msg = str(w[0].message)
    assert msg.startswith('field "medium": none of its 4 obstacles'), msg
    assert "2000 agents" in msg and "margin" in msg, msg
    # the envs warn when their first episode has none
    from fvsa_env.envs.single import FVSAEnv

    with pytest.warns(UserWarning, match="none of its 4 obstacles"):
        FVSAEnv(formation="random", n_agents=2000, field="medium")


def test_preset_fields_of_the_default_formations_still_get_their_obstacles():
    for seed in range(20):
        for field, k in [("sparse", 2), ("medium", 4), ("dense", 8)]:
            s = Scenario.random(seed, field=field)
            assert 1 <= len(s.obstacles) <= k
