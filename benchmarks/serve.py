"""The environment server against the in-process environments, in one run.

    .venv/bin/python benchmarks/serve.py                  # full: ~4 min on 2 free cores
    .venv/bin/python benchmarks/serve.py --quick          # a smoke run, ~20 s
    options: --out out/bench/serve.json  --reps 3

The server is started as its own process (``python -m fvsa_env serve --port 0``), on the
loopback address, as a user would run it; the clients are this process. Sections:

1. one environment (pentagon/medium, zero actions, whole episodes): ``FVSAEnv.step`` in
   process against ``RemoteEnv.step`` on both transports (the engine's Rust client and
   dm_env_rpc's grpcio ``Connection``), steps/s and the round trip's p50/p99;
2. the vector env on ring n = 10 (medium), 1024 and 4096 environments, zero and random
   actions: the native batch in process (``FVSAVectorEnv``) against ``RemoteVectorEnv`` on
   the server's batch, env-steps/s and their ratio (local and remote alternate, medians of
   ``--reps``);
3. 64 concurrent clients (threads of this process, each its own world of one environment):
   their aggregate steps/s;
4. the server's memory (RSS) over 10^6 env-steps of a vector world after a warm-up longer
   than an episode, beside the in-process batch's over the same steps, and over 200 worlds
   created and destroyed.

Every target is printed beside its measured figure. Nothing here asserts a timing; on a
machine of 2 cores the server and the client share them, as they would on one laptop.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from fvsa_env.envs.single import FVSAEnv  # noqa: E402
from fvsa_env.envs.vector import FVSAVectorEnv  # noqa: E402
from fvsa_env.remote import RemoteEnv, RemoteVectorEnv  # noqa: E402

RING10 = {"formation": "ring", "n_agents": 10, "field": "medium"}


def start_server() -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen(
        [sys.executable, "-m", "fvsa_env", "serve", "--port", "0", "--max-worlds", "256"],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    line = p.stdout.readline() if p.stdout else ""
    m = re.search(r"on (\S+?)( |;)", line)
    if not m:
        p.kill()
        raise RuntimeError(f"the server did not start: {line!r}")
    return p, m.group(1)


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def single_env(addr: str, seconds: float) -> dict[str, Any]:
    """Steps/s over whole episodes (zero actions), in process and remote; remote latency."""
    out: dict[str, Any] = {}
    envs = (
        ("local", FVSAEnv()),
        ("remote", RemoteEnv(addr)),
        ("remote_grpcio", RemoteEnv(addr, transport="grpc")),
    )
    for label, env in envs:
        env.reset(seed=2_000_000)
        z = np.zeros(env.action_space.shape, np.float32)
        lat = []
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            s = time.perf_counter()
            _, _, term, _, _ = env.step(z)
            lat.append(time.perf_counter() - s)
            n += 1
            if term or n % 600 == 0:
                env.reset()
        dt = time.perf_counter() - t0
        out[label] = {
            "steps_per_s": n / dt,
            "p50_us": float(np.percentile(lat, 50) * 1e6),
            "p99_us": float(np.percentile(lat, 99) * 1e6),
            "steps": n,
        }
        env.close()
    out["ratio_local_over_remote"] = out["local"]["steps_per_s"] / out["remote"]["steps_per_s"]
    return out


def vector(addr: str, num_envs: int, steps: int, reps: int, random: bool) -> dict[str, Any]:
    """Env-steps/s of the native batch in process and on the server (alternating)."""
    rng = np.random.default_rng(0)
    local = FVSAVectorEnv(num_envs=num_envs, **RING10)
    remote = RemoteVectorEnv(num_envs=num_envs, server=addr, **RING10)
    shape = local.action_space.shape
    pool = [rng.uniform(-1, 1, shape).astype(np.float32) for _ in range(8)] if random else None
    zero = np.zeros(shape, np.float32)
    rates: dict[str, list[float]] = {"local": [], "remote": []}
    for env in (local, remote):
        env.reset(seed=0)
        env.step(zero)  # warm-up: the first step builds the lane groups
    for _ in range(reps):
        for label, env in (("local", local), ("remote", remote)):
            env.reset(seed=0)
            t0 = time.perf_counter()
            for k in range(steps):
                env.step(pool[k % 8] if pool else zero)
            rates[label].append(num_envs * steps / (time.perf_counter() - t0))
    local.close()
    remote.close()
    med = {k: float(np.median(v)) for k, v in rates.items()}
    return {
        "num_envs": num_envs,
        "actions": "random" if random else "zero",
        "steps": steps,
        "local_env_steps_per_s": med["local"],
        "remote_env_steps_per_s": med["remote"],
        "ratio_local_over_remote": med["local"] / med["remote"],
        "reps": rates,
    }


def concurrent(addr: str, clients: int, seconds: float) -> dict[str, Any]:
    counts = [0] * clients
    errors: list[str] = []
    start = threading.Barrier(clients + 1)

    def work(i: int) -> None:
        try:
            env = RemoteEnv(addr, field="sparse")
            env.reset(seed=i)
            z = np.zeros(env.action_space.shape, np.float32)
            start.wait()
            end = time.perf_counter() + seconds
            while time.perf_counter() < end:
                if env.step(z)[2]:
                    env.reset()
                counts[i] += 1
            env.close()
        except Exception as e:  # reported in the table
            errors.append(f"client {i}: {e}")
            start.abort()

    ts = [threading.Thread(target=work, args=(i,), daemon=True) for i in range(clients)]
    for t in ts:
        t.start()
    start.wait()
    t0 = time.perf_counter()
    for t in ts:
        t.join(timeout=seconds + 60)
    dt = time.perf_counter() - t0
    return {
        "clients": clients,
        "aggregate_steps_per_s": sum(counts) / dt,
        "min_client_steps": min(counts),
        "errors": errors,
    }


def _own_rss_mb() -> float:
    return rss_mb(os.getpid())


def memory(addr: str, pid: int, env_steps: int, worlds: int, warmup: int) -> dict[str, Any]:
    """RSS over ``env_steps`` env-steps of a vector world of 1024 environments, after
    ``warmup`` control steps (more than an episode's 600, so that every environment's
    per-episode buffers, which grow with the episode, have reached their size), against the
    in-process batch's own RSS over the same steps; then over ``worlds`` worlds created
    and freed."""
    num_envs = 1024
    steps = max(1, env_steps // num_envs)
    out: dict[str, Any] = {"env_steps": steps * num_envs, "warmup_steps": warmup}
    for label in ("server", "in_process"):
        if label == "server":
            venv: Any = RemoteVectorEnv(num_envs=num_envs, server=addr, field="sparse")
            probe = lambda: rss_mb(pid)  # noqa: E731
        else:
            venv = FVSAVectorEnv(num_envs=num_envs, field="sparse")
            probe = _own_rss_mb
        venv.reset(seed=0)
        z = np.zeros(venv.action_space.shape, np.float32)
        for _ in range(warmup):
            venv.step(z)
        before = probe()
        samples = []
        for k in range(steps):
            venv.step(z)
            if k % max(1, steps // 10) == 0:
                samples.append(probe())
        after = probe()
        venv.close()
        out[label] = {
            "rss_mb_before": before,
            "rss_mb_after": after,
            "rss_mb_samples": samples,
            "growth": after / before - 1,
        }
    w0 = rss_mb(pid)
    for i in range(worlds):
        e = RemoteEnv(addr, field="sparse")
        e.reset(seed=i)
        e.step(np.zeros(e.action_space.shape, np.float32))
        e.close()
    w1 = rss_mb(pid)
    out.update(
        {
            "growth": out["server"]["growth"],
            "worlds_created": worlds,
            "rss_mb_before_worlds": w0,
            "rss_mb_after_worlds": w1,
            "worlds_growth": w1 / w0 - 1,
        }
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a smoke run (~20 s)")
    ap.add_argument("--reps", type=int, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench" / "serve.json")
    args = ap.parse_args(argv)
    quick = args.quick
    reps = args.reps or (1 if quick else 3)
    proc, addr = start_server()
    try:
        res: dict[str, Any] = {
            "machine": {"cpus": os.cpu_count(), "loadavg_start": list(os.getloadavg())},
            "server": addr,
        }
        res["single"] = single_env(addr, 1.0 if quick else 5.0)
        res["vector"] = []
        for n, steps in ((1024, 4 if quick else 20), (4096, 2 if quick else 8)):
            for random in (False, True):
                if quick and n == 4096 and random:
                    continue
                res["vector"].append(vector(addr, n, steps, reps, random))
        res["concurrent"] = concurrent(addr, 8 if quick else 64, 1.0 if quick else 5.0)
        res["memory"] = memory(
            addr,
            proc.pid,
            20_000 if quick else 1_000_000,
            10 if quick else 200,
            20 if quick else 700,
        )
        res["machine"]["loadavg_end"] = list(os.getloadavg())
    finally:
        proc.terminate()
        proc.wait(timeout=30)

    s, c, m = res["single"], res["concurrent"], res["memory"]
    v4096 = [v for v in res["vector"] if v["num_envs"] == 4096 and v["actions"] == "zero"]
    print(
        f"server {addr}, {res['machine']['cpus']} cores, load {res['machine']['loadavg_start'][0]:.2f}"
    )
    print("\n1. one environment (pentagon/medium, zero actions, whole episodes)")
    print(f"   {'in process':26s} {s['local']['steps_per_s']:9.0f} steps/s")
    for k, name in (
        ("remote", "remote (native transport)"),
        ("remote_grpcio", "remote (grpcio transport)"),
    ):
        r = s[k]
        print(
            f"   {name:26s} {r['steps_per_s']:9.0f} steps/s   round trip p50 {r['p50_us']:.0f} us, p99 {r['p99_us']:.0f} us"
        )
    print("\n2. vector env, ring n=10, medium")
    print("   envs  actions   in process   remote       local/remote")
    for v in res["vector"]:
        print(
            f"   {v['num_envs']:5d} {v['actions']:7s} {v['local_env_steps_per_s']:10.0f} {v['remote_env_steps_per_s']:10.0f}   {v['ratio_local_over_remote']:.2f}x"
        )
    print(
        f"\n3. {c['clients']} concurrent clients: {c['aggregate_steps_per_s']:.0f} steps/s in all (fewest steps of one client: {c['min_client_steps']}){'; errors: ' + str(c['errors']) if c['errors'] else ''}"
    )
    ms, mi = m["server"], m["in_process"]
    print(
        f"\n4. memory over {m['env_steps']} env-steps after {m['warmup_steps']} warm-up steps (1024 envs):"
    )
    print(
        f"   server     {ms['rss_mb_before']:.1f} -> {ms['rss_mb_after']:.1f} MB ({ms['growth']:+.1%})"
    )
    print(
        f"   in process {mi['rss_mb_before']:.1f} -> {mi['rss_mb_after']:.1f} MB ({mi['growth']:+.1%}, the same batch here)"
    )
    print(
        f"   server over {m['worlds_created']} worlds created and freed: {m['rss_mb_before_worlds']:.1f} -> {m['rss_mb_after_worlds']:.1f} MB"
    )
    targets = [
        (
            "remote batch, 4096 envs, within 1.25x of in process",
            "<= 1.25x",
            f"{v4096[0]['ratio_local_over_remote']:.2f}x" if v4096 else "n/a",
            bool(v4096) and v4096[0]["ratio_local_over_remote"] <= 1.25,
        ),
        (
            "remote single env from Python",
            ">= 5000 steps/s",
            f"{s['remote']['steps_per_s']:.0f}",
            s["remote"]["steps_per_s"] >= 5000,
        ),
        (
            "round trip p99 on loopback",
            "<= 1 ms",
            f"{s['remote']['p99_us'] / 1000:.2f} ms",
            s["remote"]["p99_us"] <= 1000,
        ),
        (
            "server memory flat over 1e6 steps",
            "growth < 5%",
            f"{m['growth']:+.1%}",
            m["growth"] < 0.05,
        ),
    ]
    res["targets"] = [{"target": t, "goal": g, "measured": x, "met": ok} for t, g, x, ok in targets]
    print("\ntargets")
    for t, g, x, ok in targets:
        print(f"   {t:55s} {g:16s} {x:>12s}   {'met' if ok else 'NOT MET'}")
    if quick:
        print("   (--quick: a smoke run; the targets are judged on a full run)")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=1))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
