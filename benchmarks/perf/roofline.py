"""Section 5: a roofline of the integrator's substep beside its measured cost.

The operation counts follow the structure of the substep in ``src/model/integrator.rs``: the
number of stages and of predictor terms comes from the engine's own tableau
(``_core.ARK_TABLEAU``), the number of chain links per agent from the scenario (n − 1 links
per chain), the explicit agents and obstacles from the scenario; what stays written here is
the cost of one element of each loop (one link of a spring-damper sum, one unknown of a
Thomas sweep, one predictor term), each next to the loop it describes. So a change of
scheme, of stage count or of chain structure moves the model with the code.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from fvsa_env import Scenario, _core, simulate

from .common import PRESETS, _cpuinfo, env_scenarios, median
from .table import table

#: flops of one element of each loop of the substep (add/sub/mul = 1; divisions and square
#: roots are counted apart, in DIVS, since their throughput bounds them separately)
PER_ELEMENT = {
    # LaneModel::linear_forces: −d v − s (x − C) on the diagonal
    "diagonal force": 4,
    # its link stencil: t = k((p_k+1 − p_k) − rest) + c(v_k+1 − v_k); f_k+1 −= t; f_k += t
    "spring-damper link": 8,
    # stage_rhs's stencil (implicit stages): the same without the damper
    "spring link": 5,
    # filter_error's stencil: t = k(p_k+1 − p_k), two updates
    "stiffness link": 4,
    # LaneWork::attempt, predictor: x* += a^I V_j; v* += a^E g_j + a^I f_j
    "predictor term": 6,
    # x* = x_n + h x*, v* = v_n + h v*
    "predictor close": 4,
    # stage_rhs and solve_stage: −s(x* − C); rhs = m v* + γh F; X = x* + γh V;
    # f_I = (V − v*)/(γh)
    "stage rhs and update": 3 + 3 + 2 + 2,
    # solve_both, per axis: forward (rhs − off·prev)·inv, back rhs −= c'·next
    "thomas unknown": 5,
    # new state and y − ŷ: acc = g + f; 4 multiply-adds per stage
    "combine term": 9,
    # x0 + h·x, v0 + h·v, e·h twice
    "combine close": 6,
    # filter_error besides its links and sweep: −s e_x, rhs, update
    "filter rhs and update": 2 + 3 + 2,
    # WRMS: two weights (2 abs, max, mul, add each), two squares and sums
    "wrms": 14,
    # Tridiag::factor (when h changes): off, diagonal, elimination
    "factor unknown": 13,
    # ν per explicit agent and obstacle: offset, norm, − r, |·|, max, accumulate
    "nu obstacle": 7,
    # R = q̇ + α e, (ν + Δν) R^⊥ / m + a per explicit agent
    "explicit fixed": 12,
}
#: divisions and square roots per element
DIVS = {"wrms": 2, "factor unknown": 2, "nu obstacle": 2}
#: bytes one element of a loop loads and stores (8-byte floats, 8-byte indices): what the
#: loops touch in L1, not DRAM traffic
BYTES = {
    "spring-damper link": 7 * 8 + 2 * 8,
    "spring link": 5 * 8 + 2 * 8,
    "stiffness link": 4 * 8 + 2 * 8,
    "predictor term": 5 * 8,
    "stage": 12 * 8,
    "thomas unknown": 6 * 8,
    "combine term": 6 * 8,
    "other": 24 * 8,
    "nu obstacle": 4 * 8,
}
#: latency (cycles) of one dependent add or multiply on recent x86 cores
OP_LATENCY = 4
#: assumed throughput (cycles) of a scalar division or square root
DIV_CYCLES = 4.0


def flop_model(n: int, n_explicit: int, n_obstacles: int, refactor_fraction: float) -> dict:
    """Operations per agent per accepted substep (both axes), from the tableau's structure."""
    tab = _core.ARK_TABLEAU  # the default pair's (sim.method)
    stages = int(tab["stages"])
    links = (n - 1) / n  # per agent, per chain
    e = PER_ELEMENT
    # stage st's predictor has a term for each earlier stage of a nonzero coefficient (the
    # engine leaves the zero ones out)
    implicit = [
        sum(1 for j in range(st) if tab["ae"][st][j] != 0.0 or tab["ai"][st][j] != 0.0)
        for st in range(1, stages)
    ]
    per_axis = {
        "stage 1 (linear forces, /m)": e["diagonal force"] + links * e["spring-damper link"] + 1,
        "predictors": sum(k * e["predictor term"] + e["predictor close"] for k in implicit),
        "implicit stages (springs, rhs, sweep, update)": (stages - 1)
        * (e["stage rhs and update"] + links * e["spring link"] + e["thomas unknown"]),
        "new state and error estimate": stages * e["combine term"] + e["combine close"],
        "error filter": e["filter rhs and update"]
        + links * e["stiffness link"]
        + e["thomas unknown"],
        "wrms norm": e["wrms"],
    }
    linear = 2 * sum(per_axis.values())
    refactor = 2 * e["factor unknown"] * refactor_fraction
    frac = n_explicit / n
    explicit = frac * stages * (e["explicit fixed"] + n_obstacles * e["nu obstacle"])
    div_sqrt = (
        2 * DIVS["wrms"]
        + 2 * DIVS["factor unknown"] * refactor_fraction
        + frac * stages * n_obstacles * DIVS["nu obstacle"]
    )
    b = BYTES
    bytes_axis = (
        links * (b["spring-damper link"] + (stages - 1) * b["spring link"] + b["stiffness link"])
        + sum(implicit) * b["predictor term"]
        + (stages - 1) * b["stage"]
        + stages * b["thomas unknown"]
        + stages * b["combine term"]
        + b["other"]
    )
    bytes_ = 2 * bytes_axis + frac * stages * n_obstacles * b["nu obstacle"]
    # the recurrences: one Thomas solve per implicit stage and one in the filter (forward 3
    # dependent ops, back 2), per axis; the link forces are stencils, with no chain from one
    # link to the next
    sweeps = stages
    lat_axis = sweeps * (3 + 2) * OP_LATENCY
    return {
        "stages": stages,
        "flops_per_axis": per_axis,
        "flops": linear + refactor + explicit + div_sqrt,
        "flops_linear": linear,
        "flops_refactor": refactor,
        "flops_explicit": explicit,
        "div_sqrt": div_sqrt,
        "bytes_touched": bytes_,
        "latency_cycles_axes_serial": 2 * lat_axis,
        "latency_cycles_axes_overlapped": lat_axis,
    }


def measure_bandwidth(mb: int, reps: int) -> float:
    """GB/s of a large numpy copy (read + write counted)."""
    a = np.ones(mb * (1 << 20) // 8)
    b = np.empty_like(a)
    np.copyto(b, a)
    ts = []
    for _ in range(max(reps, 3)):
        t0 = time.perf_counter()
        np.copyto(b, a)
        ts.append(time.perf_counter() - t0)
    return 2 * a.nbytes / min(ts) / 1e9


def _cpu_seconds(fn) -> float:
    t0 = time.thread_time()
    fn()
    return time.thread_time() - t0


def marginal_integrator_ns(n: int, reps: int, steps: int = 40, fine: int = 20) -> dict:
    """ns per agent-substep of the integrator alone: simulate() of a grid of n in an empty
    field (no ν, h constant) at the default substep and at dt/``fine``; the difference over
    the difference in substeps (CPU time of this thread)."""
    scn = Scenario.random(0, formation="grid", n_agents=n, field="empty")
    fine_scn = scn.replace(sim={"max_substep": scn.dt / fine})
    duration = steps * scn.dt
    simulate(scn, duration=scn.dt)
    res = {}
    for name, s in (("default", scn), ("fine", fine_scn)):
        subs = simulate(s, duration=duration).substeps
        ts = [_cpu_seconds(lambda s=s: simulate(s, duration=duration)) for _ in range(reps)]
        res[name] = (median(ts), subs)
    (t, subs), (tf, subs_f) = res["default"], res["fine"]
    return {
        "n": n,
        "substeps": subs,
        "fine_substeps": subs_f,
        "ns_per_agent_substep": (tf - t) / ((subs_f - subs) * n) * 1e9,
    }


def bench_roofline(cfg: dict, presets: list[str]) -> dict:
    cpu = _cpuinfo()
    ghz = (cpu["mhz"] or 2000.0) / 1000.0
    # flops/cycle/core: scalar f64 on 2 FP pipes (4 with FMA); AVX2 FMA: 2 ports × 4 × 2;
    # AVX-512 FMA: 2 ports × 8 × 2 where present
    peaks = {"scalar_f64_no_fma": 2, "scalar_f64_fma": 4, "avx2_fma": 16}
    if "avx512f" in cpu["flags"]:
        peaks["avx512_fma"] = 32
    bw = measure_bandwidth(cfg["bandwidth_mb"], cfg["reps"])
    cores = os.cpu_count() or 1
    out: dict[str, Any] = {
        "ghz": ghz,
        "cores": cores,
        "flops_per_cycle_per_core": peaks,
        "copy_bandwidth_gbs": bw,
        "bandwidth_array_mb": cfg["bandwidth_mb"],
        "tableau_stages": int(_core.ARK_TABLEAU["stages"]),
        "per_element_flops": PER_ELEMENT,
        "cases": [],
    }

    def bounds(fm: dict) -> dict:
        b = {f"compute_{k}_ns": fm["flops"] / (v * ghz) for k, v in peaks.items()}
        b["div_sqrt_throughput_ns"] = fm["div_sqrt"] * DIV_CYCLES / ghz
        b["bytes_at_dram_bw_ns"] = fm["bytes_touched"] / (bw / cores)
        b["latency_axes_serial_ns"] = fm["latency_cycles_axes_serial"] / ghz
        b["latency_axes_overlapped_ns"] = fm["latency_cycles_axes_overlapped"] / ghz
        return b

    # (a) the linear part alone: marginal cost per agent-substep, field empty, h constant
    for n in cfg["roofline_n"]:
        m = marginal_integrator_ns(n, cfg["reps"])
        fm = flop_model(n, 0, 0, 0.0)
        out["cases"].append(
            {
                "case": f"integrator alone, grid n={n}, field empty (marginal)",
                "measured_ns_per_agent_substep": m["ns_per_agent_substep"],
                "model": fm,
                "bounds_ns_per_agent_substep_one_core": bounds(fm),
            }
        )
    # (b) whole rollouts of the env presets (their field, env gains): ν, refactorisations,
    # sampling and metrics included
    for preset in presets:
        scns = env_scenarios(preset, [0, 1])
        simulate(scns[0], duration=0.05)
        el, subs, steps = 0.0, 0, 0
        for s in scns:
            r = simulate(s, duration=cfg["roofline_duration"])
            ts = [
                _cpu_seconds(lambda s=s: simulate(s, duration=cfg["roofline_duration"]))
                for _ in range(max(1, cfg["reps"] // 2))
            ]
            el += median(ts)
            subs += r.substeps
            steps += len(r.t) - 1
        n = scns[0].n
        n_obs = float(np.mean([len(s.obstacles) for s in scns]))
        n_expl = len(scns[0].coleaders)
        # substeps cut by the control-step boundary or by a contact change h (refactor)
        refactor = 1.0
        fm = flop_model(n, n_expl, int(round(n_obs)), refactor)
        out["cases"].append(
            {
                "case": f"simulate {preset} ({PRESETS[preset]['formation']}, n={n}, "
                f"field {PRESETS[preset]['field']}), 2 fields, whole rollout",
                "measured_ns_per_agent_substep": el / (subs * n) * 1e9,
                "substeps_per_step": subs / steps,
                "obstacles": n_obs,
                "explicit_agents": n_expl,
                "model": fm,
                "bounds_ns_per_agent_substep_one_core": bounds(fm),
            }
        )
    return out


def print_roofline(rl: dict) -> None:
    print(
        f"-- 5. roofline, one core: {rl['ghz']:.2f} GHz; peak flops/cycle "
        f"{rl['flops_per_cycle_per_core']}; copy bandwidth {rl['copy_bandwidth_gbs']:.1f} GB/s "
        f"(all cores, {rl['bandwidth_array_mb']} MB arrays); {rl['tableau_stages']}-stage "
        "tableau (from the engine)"
    )
    body = []
    for c in rl["cases"]:
        b = c["bounds_ns_per_agent_substep_one_core"]
        fm = c["model"]
        meas = c["measured_ns_per_agent_substep"]
        lat = b["latency_axes_overlapped_ns"]
        body.append(
            [
                c["case"],
                f"{fm['flops']:.0f}",
                f"{fm['bytes_touched']:.0f}",
                f"{meas:.1f}",
                f"{b['compute_scalar_f64_no_fma_ns']:.1f}",
                f"{b['compute_avx2_fma_ns']:.2f}",
                f"{b['div_sqrt_throughput_ns']:.1f}",
                f"{lat:.1f}–{b['latency_axes_serial_ns']:.1f}",
                f"{b['bytes_at_dram_bw_ns']:.1f}",
                f"{meas / lat:.2f}×",
            ]
        )
    headers = ["case (ns per agent-substep)", "flops", "bytes", "measured"]
    headers += ["scalar bound", "AVX2-FMA bound", "div/sqrt", "latency (axes overlapped–serial)"]
    headers += ["bytes from DRAM", "measured/latency"]
    print(table(headers, body))
    print(
        "   flops follow the substep's loops, with the stage count from the engine's tableau; "
        "'bytes from DRAM' = if the loops' bytes streamed from memory (they stay in cache); "
        "the latency bound is the Thomas sweeps' dependency chains, X and Y overlapped (as the "
        "engine runs them) or one after the other; the measured CPU time of this thread"
    )
    print()


def bench_lanes(cfg: dict, preset: str = "ring10", envs: int = 64) -> dict:
    """How much of a SIMD lane group would work: every env takes its own number of substeps
    per control step (error control, contacts), and a group of L lanes stepping in lockstep
    runs as long as its slowest lane. Substeps of ``envs`` single envs (fields SEED + i, the
    native vector env's) on the benchmark's window; efficiency = substeps done / (L × the
    group's maximum), per control step, for groups of consecutive envs."""
    from fvsa_env.envs.single import FVSAEnv

    from .common import SEED, action_pool, env_kwargs

    W, K = cfg["window"]
    rng = np.random.default_rng(2024)
    out: dict[str, Any] = {"preset": preset, "envs": envs, "window": [W, W + K], "rows": []}
    for kind in ("zero", "random"):
        subs = np.zeros((envs, K))
        for i in range(envs):
            env = FVSAEnv(**env_kwargs(preset))
            env.reset(seed=SEED + i)
            acts = (
                np.zeros((W + K, *env.action_space.shape), np.float32)
                if kind == "zero"
                else action_pool(rng, env.action_space.shape, W + K)
            )
            for t in range(W + K):
                _, _, term, _, _ = env.step(acts[t])
                if t >= W:
                    subs[i, t - W] = env._core.last_substeps
                if term:
                    env.reset()
            env.close()
        row: dict[str, Any] = {
            "actions": kind,
            "mean": float(subs.mean()),
            "max": float(subs.max()),
        }
        for lanes in (4, 8):
            g = subs.reshape(envs // lanes, lanes, K)
            row[f"efficiency_{lanes}_lanes"] = float(subs.sum() / (lanes * g.max(axis=1).sum()))
        out["rows"].append(row)
    return out


def print_lanes(ln: dict) -> None:
    print(
        f"-- 5b. SIMD lane groups in lockstep: {ln['preset']}, {ln['envs']} envs, control steps "
        f"[{ln['window'][0]}, {ln['window'][1]}); substeps per control step per env, and the "
        "share of lane-substeps that would do work (the rest wait for the group's slowest lane)"
    )
    body = [
        [
            r["actions"],
            f"{r['mean']:.1f}",
            f"{r['max']:.0f}",
            f"{r['efficiency_4_lanes']:.2f}",
            f"{r['efficiency_8_lanes']:.2f}",
        ]
        for r in ln["rows"]
    ]
    print(table(["actions", "mean substeps", "max", "4 lanes", "8 lanes"], body))
    print()


def _batch_window(preset: str, envs: int, kind: str, cfg: dict) -> dict[str, Any]:
    """A native batch of ``envs`` environments (1 thread) at the level ``FVSA_SIMD`` gives
    it: CPU seconds of this thread for the window's control steps, its accepted substeps in
    them, its agents, and the level and lane count it got (capped at what the CPU has)."""
    from fvsa_env.envs.common import make_batch

    from .common import SEED, action_pool, env_kwargs

    W, K = cfg["window"]
    core = make_batch(envs, 1, None, env_kwargs(preset))
    core.reset(SEED)
    shape = (envs, core.act_dim)
    rng = np.random.default_rng(7)
    acts = (
        np.zeros((W + K, *shape), np.float32) if kind == "zero" else action_pool(rng, shape, W + K)
    )
    for t in range(W):
        core.step(acts[t])

    def substeps() -> int:
        return sum(int(core.metrics(i)["substeps_total"]) for i in range(envs))

    s0 = substeps()
    t0 = time.thread_time()
    for t in range(W, W + K):
        core.step(acts[t])
    el = time.thread_time() - t0
    # an autoreset restarts an environment's count, so the count is a lower bound when
    # resets happened: the window is short
    return {
        "seconds": el,
        "substeps": substeps() - s0,
        "agents": int(core.scenario(0).n),
        "level": core.simd,
        "lanes": core.lanes,
    }


def bench_simd(cfg: dict, presets: list[str], envs: int = 256) -> dict:
    """The native batch (one thread) at every SIMD level this CPU has, the same fields and
    actions: CPU time per env-step and per agent-substep, against the scalar level measured
    in the same run (levels alternate within each repetition, so load falls on all alike).
    The level is read from ``FVSA_SIMD`` when a batch is built."""
    from fvsa_env import _core

    if not hasattr(_core, "simd_detected"):
        return {"skipped": "this build of fvsa_env has no SIMD levels"}
    levels = ["scalar", "avx2", "avx512"]
    out: dict[str, Any] = {"envs": envs, "window": list(cfg["window"]), "rows": []}
    K = cfg["window"][1]
    old = os.environ.get("FVSA_SIMD")
    try:
        for preset in presets:
            for kind in ("zero", "random"):
                runs: dict[str, list[dict]] = {lv: [] for lv in levels}
                for _ in range(cfg["reps"]):
                    for lv in levels:
                        os.environ["FVSA_SIMD"] = lv
                        runs[lv].append(_batch_window(preset, envs, kind, cfg))
                base = median([r["seconds"] for r in runs["scalar"]])
                for lv, rs in runs.items():
                    last = rs[-1]
                    if last["level"] != lv:
                        continue  # this CPU lacks the level
                    el = median([r["seconds"] for r in rs])
                    out["rows"].append(
                        {
                            "preset": preset,
                            "actions": kind,
                            "level": lv,
                            "lanes": last["lanes"],
                            "us_per_env_step": el / (envs * K) * 1e6,
                            "ns_per_agent_substep": el / (last["substeps"] * last["agents"]) * 1e9,
                            "substeps_per_env_step": last["substeps"] / (envs * K),
                            "speedup_vs_scalar": base / el,
                        }
                    )
    finally:
        if old is None:
            os.environ.pop("FVSA_SIMD", None)
        else:
            os.environ["FVSA_SIMD"] = old
    out["detected"] = _core.simd_detected()
    return out


def print_simd(sm: dict) -> None:
    if "skipped" in sm:
        print(f"-- 5c. SIMD levels: skipped ({sm['skipped']})\n")
        return
    print(
        f"-- 5c. SIMD levels of the native batch: {sm['envs']} envs, 1 thread, control steps "
        f"[{sm['window'][0]}, {sm['window'][0] + sm['window'][1]}) after reset; CPU time of "
        f"this thread; this CPU has up to {sm['detected']}"
    )
    body = [
        [
            r["preset"],
            r["actions"],
            f"{r['level']} ({r['lanes']} lane{'s' if r['lanes'] > 1 else ''})",
            f"{r['us_per_env_step']:.2f}",
            f"{r['ns_per_agent_substep']:.1f}",
            f"{r['substeps_per_env_step']:.1f}",
            f"{r['speedup_vs_scalar']:.2f}×",
        ]
        for r in sm["rows"]
    ]
    headers = ["preset", "actions", "level", "µs/env-step", "ns/agent-substep"]
    headers += ["substeps/env-step", "vs scalar"]
    print(table(headers, body))
    print()
