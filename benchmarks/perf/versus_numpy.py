"""Section 2: a plain numpy batched explicit implementation of the same equations
(``benchmarks/numpy_baseline.py``) at its largest stable substep, as the ratio fvsa/numpy on
the same fields, and both integrators' accuracy against the Radau reference.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy_baseline import NumpyBatch, empirical_stability_substeps, linear_stability_substeps

from fvsa_env import simulate

from .common import SEED, env_scenarios, median, n_agents
from .table import fmt, table


def bench_numpy(cfg: dict, env_rows: list[dict], presets: list[str]) -> dict:
    out: dict[str, Any] = {"scheme": "symplectic", "presets": {}}
    for preset in presets:
        n = n_agents(preset)
        first = [env_scenarios(preset, [SEED])[0].to_dict()]
        t0 = time.perf_counter()
        lin = linear_stability_substeps(first)
        if cfg["stability_trials"] > 0:
            search = empirical_stability_substeps(
                first,
                horizon=cfg["stability_horizon"],
                start=lin,
                max_trials=cfg["stability_trials"],
                linear=lin,
            )
        else:  # the linear bound alone: the fewest substeps, so the fastest numpy
            search = {"horizon": 0.0, "trials": [], "resolved": False, "substeps": None}
        emp = search["substeps"]
        if cfg["quick"] or emp is None:
            # a short horizon cannot see a slowly growing mode: never go below the linear bound
            used = max(lin, emp or lin)
        else:
            used = emp
        p = {
            "n": n,
            "linear_substeps": lin,
            "empirical_substeps": emp,
            "substeps_used": used,
            "h": 0.05 / used,
            "search": search,
            "search_seconds": time.perf_counter() - t0,
            "batches": [],
        }
        for B in cfg["numpy_batches"]:
            # the fields the vector env plays after reset(seed=SEED): SEED + i
            ds = [s.to_dict() for s in env_scenarios(preset, [SEED + i for i in range(B)])]
            nb = NumpyBatch(ds, used)
            S = cfg["numpy_substeps"]
            times = []
            for _ in range(cfg["reps"]):
                nb.reset()
                nb.substep()
                nb.substep()
                t1 = time.perf_counter()
                for _ in range(S):
                    nb.substep()
                times.append(time.perf_counter() - t1)
            rates = [B * S / (t * used) for t in times]
            entry = {
                "batch": B,
                "timed_substeps": S,
                "us_per_substep": median(times) / S * 1e6,
                "ns_per_agent_substep": median(times) / S / (B * n) * 1e9,
                "env_steps_per_s": median(rates),
                "agent_steps_per_s": median(rates) * n,
            }
            for T in (1, 2):
                match = [
                    r
                    for r in env_rows
                    if r.get("preset") == preset
                    and r.get("interface") == "gymnasium.make_vec"
                    and r.get("num_envs") == B
                    and r.get("threads") == T
                    and r.get("actions") == "zero"
                ]
                if match:
                    m = match[0]
                    entry[f"fvsa_vector_t{T}_env_steps_per_s"] = m["env_steps_per_s"]
                    entry[f"ratio_fvsa_t{T}_over_numpy"] = (
                        m["env_steps_per_s"] / entry["env_steps_per_s"]
                    )
                    if "episode_avg_env_steps_per_s_est" in m:
                        entry[f"ratio_fvsa_t{T}_over_numpy_episode_avg_est"] = (
                            m["episode_avg_env_steps_per_s_est"] / entry["env_steps_per_s"]
                        )
            p["batches"].append(entry)
        out["presets"][preset] = p
    return out


def bench_accuracy(cfg: dict, numpy_res: dict) -> dict:
    """Max position error against Radau (rtol 1e-9) of the engine and of the numpy baseline."""
    from fvsa_env.testing.reference import reference_rollout

    H = cfg["accuracy_horizon"]
    # a short start-goal distance, so that the formation passes its obstacles within H
    scn = env_scenarios("n5", [3], field={"preset": "medium", "distance": [6.0, 7.0]})[0]
    d = scn.to_dict()
    t0 = time.perf_counter()
    _, ref = reference_rollout(d, duration=H)
    ref_s = time.perf_counter() - t0
    cl = []
    for o in d["obstacles"]:
        c = np.asarray(o["center"])
        cl.append(np.linalg.norm(ref - c, axis=2) - o["radius"])
    min_clear = float(np.min(cl)) if cl else float("inf")
    res: dict[str, Any] = {
        "scenario": "pentagon, field medium with start-goal distance 6-7 m, seed 3, env gains "
        f"{d['controller']}",
        "horizon_s": H,
        "reference_seconds": ref_s,
        "min_clearance_m": min_clear,
        "engine": [],
        "numpy": [],
    }
    default_tol = scn.to_dict()["sim"]["rtol"]
    for tol in cfg["tolerances"]:
        s = scn.replace(sim={"rtol": tol, "atol": tol})
        t1 = time.perf_counter()
        r = simulate(s, duration=H)
        el = time.perf_counter() - t1
        res["engine"].append(
            {
                "tolerance": tol,
                "default": tol == default_tol,
                "max_error_m": float(np.abs(r.positions - ref).max()),
                "substeps_per_step": r.substeps / (len(r.t) - 1),
                "seconds": el,
            }
        )
    n5 = numpy_res["presets"].get("n5")
    N = n5["substeps_used"] if n5 else linear_stability_substeps([d])
    for scheme in ("symplectic", "heun"):
        nb = NumpyBatch([d], N, scheme=scheme)
        t1 = time.perf_counter()
        _, pos = nb.rollout(H)
        el = time.perf_counter() - t1
        res["numpy"].append(
            {
                "scheme": scheme,
                "substeps_per_step": N,
                "max_error_m": float(np.abs(pos[:, 0] - ref).max()),
                "seconds": el,
            }
        )
    return res


def print_numpy(res: dict) -> None:
    nm = res["numpy"]
    print(
        "-- 2. plain numpy batched explicit baseline (semi-implicit Euler at its largest stable "
        "h), the fields the vector env plays (0..B-1), zero actions;\n   fvsa = native vector "
        "env (obs, rewards, autoreset) at num_envs = B on the timed window; '≈ ep' = with the "
        "episode-average estimate of fvsa; numpy cost per substep does not depend on the state"
    )

    def ratio(b: dict, key: str) -> str:
        return fmt(b[key]) + "×" if key in b else "—"

    body = []
    for preset, p in nm["presets"].items():
        for b in p["batches"]:
            body.append(
                [
                    preset,
                    f"{p['substeps_used']} ({p['linear_substeps']} lin, "
                    + (f"{p['empirical_substeps']} emp)" if p["search"]["resolved"] else "emp —)"),
                    f"{p['h']:.3g}",
                    b["batch"],
                    f"{b['us_per_substep']:.0f}",
                    fmt(b["env_steps_per_s"]),
                    fmt(b.get("fvsa_vector_t1_env_steps_per_s")),
                    ratio(b, "ratio_fvsa_t1_over_numpy"),
                    ratio(b, "ratio_fvsa_t2_over_numpy"),
                    ratio(b, "ratio_fvsa_t1_over_numpy_episode_avg_est"),
                ]
            )
    headers = ["preset", "substeps/step N", "h (s)", "batch", "µs/substep"]
    headers += ["numpy env-steps/s", "fvsa 1 thr", "fvsa/numpy 1 thr", "fvsa/numpy 2 thr"]
    headers += ["fvsa/numpy 1 thr ≈ ep"]
    print(table(headers, body))
    for preset, p in nm["presets"].items():
        s = p["search"]
        print(
            f"   {preset}: stability search over {s['horizon']} s, trials (N, diverged at t) "
            f"{s['trials']}, resolved={s['resolved']}"
        )
    print()

    acc = res["accuracy"]
    print(
        f"-- accuracy against Radau (rtol 1e-9) over {acc['horizon_s']} s: {acc['scenario']}; "
        f"min clearance on the reference path {acc['min_clearance_m']:.3f} m"
    )
    body = []
    for e in acc["engine"]:
        body.append(
            [
                f"engine ARK3(2)4L[2]SA, rtol = atol = {e['tolerance']:g}"
                + (" (default)" if e["default"] else ""),
                f"{e['substeps_per_step']:.1f}",
                f"{e['max_error_m']:.2e}",
                f"{e['seconds'] * 1e3:.1f}",
            ]
        )
    for e in acc["numpy"]:
        body.append(
            [
                f"numpy {e['scheme']}",
                e["substeps_per_step"],
                f"{e['max_error_m']:.2e}",
                f"{e['seconds'] * 1e3:.0f}",
            ]
        )
    print(table(["integrator", "substeps/step", "max |Δq| (m)", "ms"], body))
    print()
