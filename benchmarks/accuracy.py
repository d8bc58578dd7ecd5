"""Accuracy of the engine against an independent stiff reference (scipy Radau, rtol 1e-10).

    python benchmarks/accuracy.py                     # 5 fields per preset (120) + paper; ~10 min
    python benchmarks/accuracy.py --per-preset 1 --json out/bench/accuracy.json
    python benchmarks/accuracy.py --per-preset 1 --u-max 3       # with the actuator limit

Cases: every shipped scenario (fvsa_env/scenarios: the paper's figures), and random fields of
every formation preset (pentagon, wedge, line, grid, ring, random) × every field preset
(sparse, medium, dense, gap) at the preset's tuned gains, seeds 3 000 000 + 1000·p + k.

Judgement: the engine at its defaults, its dense output (cubic Hermite between accepted
substeps) against the Radau solution, every 1 ms, over the whole episode up to the first
time the reference comes within 5 mm of an obstacle boundary (found by root finding, so
between the 1 ms points too). The error of a case is the largest distance between an
agent's two positions over that window; the summary gives besides it the same error at the
accepted substeps themselves (no interpolation), which tells the integrator's error from
the dense output's. The script prints every case, the distribution of
the errors (median, 95th percentile, worst) and of substeps per control step, and a
stability table at the paper's K = 5500, C = 12000 for control steps up to 0.25 s.

``--method ark3,ark4,ark5`` judges each integrator pair (``sim.method``) on every case
against the one reference, and prints the distribution per pair; ``ark4/ars`` is a pair with
the other contact scheme (``sim.contact_scheme = "ars"``: ARS(2,2,2) substeps without error
test inside obstacles).

``--contacts N`` judges contacts besides: for every preset, the first N fields (seeds
3 100 000 + 1000·p + k, k < 60) whose run at the defaults enters an obstacle. The reference
is then solved over the whole episode, and every 1 ms the two are compared: the penetration
depth (the smallest obstacle clearance of any agent, negative inside), and the path after the
contact (the largest distance between an agent's two positions from the reference's first
entry into an obstacle to the end). The target: both within 1 cm, or within 5 % of the depth.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import fvsa_env
from fvsa_env import presets
from fvsa_env.gains import tuned_gains
from fvsa_env.testing.reference import JUDGE_STEP, dense_reference, obstacle_clearance

FORMATIONS = presets.FORMATIONS
FIELDS = presets.OBSTACLE_FIELDS
#: The accuracy bound the defaults are chosen to meet (m).
BOUND = 1e-3


def paper_cases() -> list[tuple[str, fvsa_env.Scenario]]:
    return [
        (p.stem, fvsa_env.Scenario.load(p)) for p in sorted(fvsa_env.scenarios.DIR.glob("*.toml"))
    ]


def random_cases(per_preset: int) -> list[tuple[str, fvsa_env.Scenario]]:
    out = []
    for p, (fo, fi) in enumerate((fo, fi) for fo in FORMATIONS for fi in FIELDS):
        for k in range(per_preset):
            seed = 3_000_000 + 1000 * p + k
            s = fvsa_env.Scenario.random(
                seed, formation=fo, field=fi, controller=tuned_gains(fo, fi)
            )
            out.append((f"{fo}/{fi} #{seed}", s))
    return out


def with_method(s: fvsa_env.Scenario, method: str | None) -> fvsa_env.Scenario:
    """``s`` with the integrator pair ``method`` (NAME or NAME/SCHEME, SCHEME its
    ``sim.contact_scheme``; None: the scenario's own)."""
    if method is None:
        return s
    name, _, scheme = method.partition("/")
    return s.replace(sim={"method": name, **({"contact_scheme": scheme} if scheme else {})})


#: The contact target (m): depth and path after a contact within this, or within
#: CONTACT_SHARE of the depth.
CONTACT_BOUND = 0.01
CONTACT_SHARE = 0.05


def contact_cases(per_preset: int, over: dict, wanted: set) -> list[tuple[str, fvsa_env.Scenario]]:
    """For every preset (of ``wanted``, if any), the first ``per_preset`` fields whose run
    enters an obstacle."""
    out = []
    for p, (fo, fi) in enumerate((fo, fi) for fo in FORMATIONS for fi in FIELDS):
        if wanted and f"{fo}/{fi}" not in wanted:
            continue
        found = 0
        for k in range(60):
            seed = 3_100_000 + 1000 * p + k
            s = fvsa_env.Scenario.random(
                seed, formation=fo, field=fi, controller=tuned_gains(fo, fi)
            )
            s = s.replace(**over) if over else s
            if fvsa_env.simulate(s).metrics["min_obstacle_clearance"] < 0.0:
                out.append((f"{fo}/{fi} #{seed}", s))
                found += 1
                if found == per_preset:
                    break
    return out


def run_methods(s: fvsa_env.Scenario, methods: list[str | None]) -> list[tuple]:
    """(method, dense rollout, engine seconds) of ``s`` with each pair of ``methods``."""
    runs = []
    for method in methods:
        sm = with_method(s, method)
        t0 = time.perf_counter()
        r = fvsa_env.simulate(sm, dense=True)
        runs.append((method, r, time.perf_counter() - t0))
    return runs


def judge_contact(name: str, s: fvsa_env.Scenario, methods: list[str | None]) -> list[dict]:
    """Penetration depth and path after the contact of each pair against one Radau solution
    over the whole episode (no stop at the first approach)."""
    runs = run_methods(s, methods)
    steps = int(round(runs[0][1].t[-1] / JUDGE_STEP))
    times = np.arange(steps + 1) * JUDGE_STEP
    t1 = time.perf_counter()
    _, ref, model = dense_reference(s.to_dict(), list(s.coleaders), times, until_approach=False)
    ref_s = time.perf_counter() - t1
    c_ref = obstacle_clearance(model, ref)
    first = int(np.argmax(c_ref < 0.0)) if (c_ref < 0.0).any() else len(times) - 1
    out = []
    for method, r, engine_s in runs:
        eng = r.interpolate(times)
        err = np.linalg.norm(eng - ref, axis=2).max(axis=1)
        depth_ref, depth = float(c_ref.min()), float(obstacle_clearance(model, eng).min())
        per_step = np.asarray(r.substeps_per_step, dtype=float)
        allowed = max(CONTACT_BOUND, CONTACT_SHARE * max(-depth_ref, 0.0))
        depth_err, path_err = abs(depth - depth_ref), float(err[first:].max())
        out.append(
            {
                "case": name,
                "method": method or s.to_dict()["sim"].get("method", "default"),
                "n": int(s.n),
                "depth_ref_m": depth_ref,
                "depth_m": depth,
                "depth_err_m": depth_err,
                "path_err_after_contact_m": path_err,
                "err_before_contact_m": float(err[: first + 1].max()),
                "allowed_m": allowed,
                "within": bool(depth_err <= allowed and path_err <= allowed),
                "substeps": int(r.substeps),
                "substeps_per_step_mean": float(per_step.mean()),
                "rejected": int(r.metrics["rejected_steps"]),
                "engine_ms": 1e3 * engine_s,
                "reference_s": ref_s,
            }
        )
    return out


def judge(name: str, s: fvsa_env.Scenario, methods: list[str | None]) -> list[dict]:
    """Max position error of the engine against Radau up to the first 5 mm approach, for
    each integrator pair of ``methods`` (None: the scenario's), against one reference."""
    runs = run_methods(s, methods)
    steps = int(round(runs[0][1].t[-1] / JUDGE_STEP))
    times = np.arange(steps + 1) * JUDGE_STEP
    # the reference at the judging grid and at every run's accepted substeps, in one solve
    every = np.unique(np.concatenate([times, *(r.dense_t for _, r, _ in runs)]))
    every = every[every <= times[-1]]
    t1 = time.perf_counter()
    tj, ref, _ = dense_reference(s.to_dict(), list(s.coleaders), every)
    ref_s = time.perf_counter() - t1
    grid = np.searchsorted(every, times)
    grid = grid[grid < len(tj)]
    out = []
    for method, r, engine_s in runs:
        at = np.searchsorted(every, r.dense_t)
        keep = (at < len(tj)) & (every[np.minimum(at, len(every) - 1)] == r.dense_t)
        nodal = np.linalg.norm(r.dense_positions[keep] - ref[at[keep]], axis=2).max()
        out.append(row(name, s, method, r, engine_s, tj[grid], ref[grid], ref_s, nodal))
    return out


def row(name, s, method, r, engine_s, tj, ref, ref_s, nodal) -> dict:
    eng = r.interpolate(tj)
    err = np.linalg.norm(eng - ref, axis=2).max(axis=1)
    per_step = np.asarray(r.substeps_per_step, dtype=float)
    return {
        "case": name,
        "method": method or s.to_dict()["sim"].get("method", "default"),
        "n": int(s.n),
        "nu_gain": float(s.to_dict()["controller"]["nu_gain"]),
        "max_err_m": float(err.max()),
        "nodal_err_m": float(nodal),
        "judged_until_s": float(tj[-1]),
        "episode_s": float(r.t[-1]),
        "contact": bool(tj[-1] < r.t[-1] - 1e-9),
        "min_clearance_m": float(r.metrics["min_obstacle_clearance"]),
        "substeps_per_step_mean": float(per_step.mean()),
        "substeps_per_step_max": float(per_step.max()),
        "rejected": int(r.metrics["rejected_steps"]),
        "saturated_fraction": float(r.metrics["saturated_fraction"]),
        "engine_ms": 1e3 * engine_s,
        "reference_s": ref_s,
    }


def summary(rows: list[dict]) -> dict:
    e = np.array([r["max_err_m"] for r in rows])
    sub = np.array([r["substeps_per_step_mean"] for r in rows])
    return {
        "cases": len(rows),
        "err_median": float(np.median(e)),
        "err_p95": float(np.percentile(e, 95)),
        "err_max": float(e.max()),
        "nodal_err_median": float(np.median([r["nodal_err_m"] for r in rows])),
        "nodal_err_max": float(max(r["nodal_err_m"] for r in rows)),
        "within_bound": int((e <= BOUND).sum()),
        "substeps_median": float(np.median(sub)),
        "substeps_p95": float(np.percentile(sub, 95)),
        "substeps_max": float(max(r["substeps_per_step_max"] for r in rows)),
    }


def stability() -> list[dict]:
    out = []
    s = fvsa_env.Scenario.load("fig3")
    for dt in (0.01, 0.05, 0.1, 0.25):
        r = fvsa_env.simulate(s, dt=dt)
        out.append(
            {
                "dt": dt,
                "finite": bool(np.isfinite(r.positions).all()),
                "final_goal_error_m": r.metrics["final_goal_error"],
                "substeps": r.substeps,
            }
        )
    return out


def judge_contacts(per_preset: int, over: dict, methods: list[str | None], wanted: set) -> list:
    """The contact judgement of ``--contacts``: prints every case and each pair's summary."""
    if per_preset <= 0:
        return []
    print(
        f"\n{'contact case':30s} {'method':>8s} {'depth ref (m)':>13s} {'depth err':>10s} "
        f"{'path err':>9s} {'allowed':>8s} {'substeps/step':>13s} {'rejected':>8s}"
    )
    rows = []
    for name, s in contact_cases(per_preset, over, wanted):
        for r in judge_contact(name, s, methods):
            rows.append(r)
            print(
                f"{r['case']:30s} {r['method']:>8s} {r['depth_ref_m']:13.4f} "
                f"{r['depth_err_m']:10.2e} {r['path_err_after_contact_m']:9.2e} "
                f"{r['allowed_m']:8.3f} {r['substeps_per_step_mean']:13.1f} {r['rejected']:8d}",
                flush=True,
            )
    for m in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == m]
        depth = np.array([r["depth_err_m"] for r in mine])
        path = np.array([r["path_err_after_contact_m"] for r in mine])
        sub = np.array([r["substeps_per_step_mean"] for r in mine])
        print(
            f"contacts {m}: {len(mine)} cases, {sum(r['within'] for r in mine)} within the "
            f"target (depth and path after the contact within {CONTACT_BOUND:g} m or "
            f"{100 * CONTACT_SHARE:g} % of the depth); depth error median {np.median(depth):.2e} "
            f"m, worst {depth.max():.2e} m; path after the contact median {np.median(path):.2e} "
            f"m, worst {path.max():.2e} m; substeps/step mean {sub.mean():.2f}"
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--per-preset", type=int, default=5, help="random fields per preset")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--rtol", type=float, default=None, help="override sim.rtol")
    ap.add_argument("--atol", type=float, default=None, help="override sim.atol")
    ap.add_argument(
        "--atol-velocity", type=float, default=None, help="override sim.atol_velocity (m/s)"
    )
    ap.add_argument(
        "--method",
        default="",
        help="comma list of integrator pairs (ark3, ark4, ark5), each judged against the same "
        "reference (default: the scenarios' own)",
    )
    ap.add_argument("--no-paper", action="store_true", help="only the random fields")
    ap.add_argument(
        "--cases",
        default="",
        help="comma list of case names (a paper scenario's file stem, or formation/field for "
        "a random preset's fields): only these (default: every case)",
    )
    ap.add_argument(
        "--u-max", type=float, default=None, help="actuator limit u_max (m/s²) on every case"
    )
    ap.add_argument(
        "--sensing-range", type=float, default=None, help="sensing range (m) on every case"
    )
    ap.add_argument(
        "--contact-tol-scale",
        type=float,
        default=None,
        help="override sim.contact_tol_scale (the tolerances' factor in a contact)",
    )
    ap.add_argument(
        "--contacts",
        type=int,
        default=0,
        help="contact fields per preset, judged on depth and path after the contact",
    )
    ap.add_argument("--no-stability", action="store_true", help="skip the stability table")
    args = ap.parse_args()
    over: dict = {}
    tols = (
        ("rtol", args.rtol),
        ("atol", args.atol),
        ("atol_velocity", args.atol_velocity),
        ("contact_tol_scale", args.contact_tol_scale),
    )
    sim = {k: v for k, v in tols if v is not None}
    if sim:
        over["sim"] = sim
    if args.u_max is not None:
        over["actuator"] = {"u_max": args.u_max}
    if args.sensing_range is not None:
        over["sensing"] = {"range": args.sensing_range}
    methods: list[str | None] = [m for m in args.method.split(",") if m] or [None]
    rows = {"paper": [], "random": []}
    print(
        f"{'case':30s} {'method':>6s} {'n':>3s} {'g':>5s} {'max err (m)':>12s} "
        f"{'judged (s)':>10s} {'substeps/step':>14s} {'max':>5s} {'sat':>5s} "
        f"{'engine ms':>9s} {'Radau s':>8s}"
    )
    wanted = {c for c in args.cases.split(",") if c}
    kinds = [("paper", [] if args.no_paper else paper_cases())]
    kinds.append(("random", random_cases(args.per_preset)))
    for kind, cases in kinds:
        for name, s in cases:
            if wanted and name not in wanted and name.split(" #")[0] not in wanted:
                continue
            for r in judge(name, s.replace(**over) if over else s, methods):
                rows[kind].append(r)
                print(
                    f"{r['case']:30s} {r['method']:>6s} {r['n']:3d} {r['nu_gain']:5.0f} "
                    f"{r['max_err_m']:12.2e} {r['judged_until_s']:10.3f} "
                    f"{r['substeps_per_step_mean']:14.1f} {r['substeps_per_step_max']:5.0f} "
                    f"{r['saturated_fraction']:5.2f} {r['engine_ms']:9.1f} "
                    f"{r['reference_s']:8.1f}",
                    flush=True,
                )
    summ = {
        f"{k} {m}": summary([r for r in v if r["method"] == m])
        for k, v in rows.items()
        for m in dict.fromkeys(r["method"] for r in v)
    }
    contact_rows = judge_contacts(args.contacts, over, methods, wanted)
    for k, v in summ.items():
        print(
            f"{k}: {v['cases']} cases, error median {v['err_median']:.2e} m, p95 "
            f"{v['err_p95']:.2e} m, worst {v['err_max']:.2e} m ({v['within_bound']} within "
            f"{BOUND:g} m); at the substeps (no interpolation) median "
            f"{v['nodal_err_median']:.2e} m, worst {v['nodal_err_max']:.2e} m; substeps/step median {v['substeps_median']:.1f}, p95 "
            f"{v['substeps_p95']:.1f}, worst step {v['substeps_max']:.0f}"
        )
    stab = [] if args.no_stability else stability()
    if stab:
        print(
            f"\n{'dt (s)':>7s} {'finite':>7s} {'final goal err (m)':>19s} {'substeps':>9s}   (fig3, K=5500, C=12000)"
        )
    for r in stab:
        print(
            f"{r['dt']:7.2f} {r['finite']!s:>7s} {r['final_goal_error_m']:19.2e} {r['substeps']:9d}"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {"cases": rows, "summary": summ, "contacts": contact_rows, "stability": stab},
                indent=2,
            )
            + "\n"
        )


if __name__ == "__main__":
    main()
