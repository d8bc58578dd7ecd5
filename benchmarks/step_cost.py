"""Cost of the analytic closed loop per preset: ms per episode and integrator substeps per
control step, on the same random fields for every engine build.

    python benchmarks/step_cost.py                      # 40 fields per preset, ~1 min
    python benchmarks/step_cost.py --fields 10 --json out/bench/step_cost.json
    python benchmarks/step_cost.py --compare-with ../old/fvsa_env   # an older build, same run
    python benchmarks/step_cost.py --actions zero,smooth,random --compare-with ../old/fvsa_env

Every formation preset (pentagon, wedge, line, grid, ring, random) × every field preset
(sparse, medium, dense, gap), at the preset's tuned gains (``fvsa_env.gains``), fields
``Scenario.random(seed)`` for seeds 4 000 000 + 1000·p + k. The script uses only
``Scenario.random``, ``simulate`` and ``Rollout.substeps``, so it measures an older build
too: ``--compare-with DIR`` imports the ``fvsa_env`` package in DIR (a checkout of another
commit, built with ``make build``) under another name and times both builds field by field,
alternating, in the same process (the same load on the machine for both), and checks that
the two builds' rollouts (positions, velocities, controls, substeps) are the same bits.

``--actions zero,smooth,random`` measures the environments instead, under residual actions
held over each control step: substeps and rejected steps per control step, for one env
(``_core.CoreEnv``, ``--single-steps`` control steps) and the native vector env
(``_core.CoreBatch``, ``--num-envs`` envs for ``--vector-steps`` steps), over whole episodes
with autoreset (an episode ends on success or after ``MAX_EPISODE_STEPS``), on the presets
of ``--env-presets``. The actions: ``zero``; ``random``, uniform on [−1, 1] and drawn anew
every control step (the jumps of an exploring policy); ``smooth``, an Ornstein–Uhlenbeck
process per action component (stationary standard deviation 0.5, correlation time 0.5 s,
clipped to [−1, 1]; a change of about 0.2 per control step). Both builds see the same action
streams and the same seeds; the substeps are counted by the engines' own metrics
(``substeps_total``, ``rejected_steps``). The target printed beside the figures: random
actions at most 1.3× the substeps of zero actions, with at most 3 % of the attempts
rejected.

``--sim KEY=VALUE,...`` gives this build's episodes these integrator settings (the scenario's
``sim.max_substep``, ``sim.rtol``, ``sim.atol``, ``sim.atol_velocity``, ``sim.method``,
``sim.contact_scheme``; the envs' ``sim`` keyword), the other build keeping its defaults: an
alternative measured against the engine as it is, before it becomes a default.
``--method ark3,ark4,ark5`` runs this build with each of these integrator pairs
(``sim.method``), as separate builds of the same run: field by field (or action stream by
action stream) alternating, under the same load.
``--method ark3,ark4@1e-6`` gives a pair its own tolerance (rtol = atol), for the
fields; ``--method ark4,ark4/ars`` runs a pair with another contact scheme
(``sim.contact_scheme``). The per-preset table counts besides the fields whose run enters an
obstacle and their substeps, and the last lines give every method against the first. ``--rtol T --atol T`` set the fields' tolerances (the analytic closed loop only: the
environments take ``--sim``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path
from types import ModuleType

import numpy as np

import fvsa_env
from fvsa_env import presets
from fvsa_env.gains import tuned_gains

FORMATIONS = presets.FORMATIONS
FIELDS = presets.OBSTACLE_FIELDS


def load_other(path: Path) -> ModuleType:
    """The fvsa_env package in ``path`` (with its built extension) as module ``fvsa_other``."""
    spec = importlib.util.spec_from_file_location(
        "fvsa_other", path / "__init__.py", submodule_search_locations=[str(path)]
    )
    if spec is None or spec.loader is None:
        raise SystemExit(f"error: no package at {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["fvsa_other"] = mod
    spec.loader.exec_module(mod)
    return mod


#: this build's integrator settings (``--sim``)
SIM: dict[str, float | str] = {}
#: Settings of ``sim`` that ``--rtol``, ``--atol`` replace in the fields' scenarios (every build).
SIM_OVERRIDES: dict[str, float] = {}


def sim_of(
    pkg: ModuleType, method: str | None, fields: dict[str, float] | None = None
) -> dict[str, float | str]:
    """The ``sim`` settings a build runs with: this build's ``--sim``, then ``fields`` (the
    fields' ``--rtol``/``--atol``), then the pair of ``--method`` (NAME, NAME@TOL with TOL its
    rtol = atol, and either with /SCHEME, its ``sim.contact_scheme``)."""
    over: dict[str, float | str] = dict(SIM) if pkg is fvsa_env else {}
    over.update(fields or {})
    if method is not None:
        method, _, scheme = method.partition("/")
        name, _, tol = method.partition("@")
        over["method"] = name
        if tol:
            over["rtol"] = over["atol"] = float(tol)
        if scheme:
            over["contact_scheme"] = scheme
    return over


def one(pkg: ModuleType, gains, seed: int, formation: str, field: str, method: str | None):
    s = pkg.Scenario.random(seed, formation=formation, field=field, controller=gains)
    over = sim_of(pkg, method, SIM_OVERRIDES)
    if over:
        s = s.replace(sim=over)
    t0 = time.perf_counter()
    r = pkg.simulate(s)
    ms = 1e3 * (time.perf_counter() - t0)
    return ms, r.substeps / (len(r.t) - 1), int(s.n), r


def stats(ms: list[float], per_step: list[float], contact: list[bool]) -> dict:
    """Cost over the fields, and over the fields whose run enters an obstacle (``contact``:
    the run's minimum obstacle clearance below 0)."""
    c = np.asarray(contact, dtype=bool)
    sub = np.asarray(per_step)
    return {
        "ms_per_episode_median": float(np.median(ms)),
        "ms_per_episode_mean": float(np.mean(ms)),
        "substeps_per_step_mean": float(np.mean(per_step)),
        "substeps_per_step_max": float(np.max(per_step)),
        "contact_fields": int(c.sum()),
        "contact_substeps_per_step_mean": float(sub[c].mean()) if c.any() else float("nan"),
        "contact_ms_per_episode_mean": float(np.asarray(ms)[c].mean()) if c.any() else float("nan"),
    }


def builds_of(
    other: ModuleType | None, methods: list[str]
) -> list[tuple[str, ModuleType, str | None]]:
    """The builds a run measures: (label, package, integrator method or None)."""
    if methods:
        out = [(m, fvsa_env, m) for m in methods]
    else:
        out = [("this", fvsa_env, None)]
    return out + ([("other", other, None)] if other is not None else [])


def measure(
    formation: str, field: str, p: int, fields: int, other: ModuleType | None, methods: list[str]
) -> dict:
    gains = tuned_gains(formation, field)
    builds = builds_of(other, methods)
    runs: dict[str, tuple[list[float], list[float], list[bool]]] = {
        b[0]: ([], [], []) for b in builds
    }
    n = 0
    identical = True
    for k in range(fields):
        seed = 4_000_000 + 1000 * p + k
        pkgs = builds if k % 2 == 0 else builds[::-1]
        rollouts = {}
        for name, pkg, method in pkgs:
            ms, sub, n, rollouts[name] = one(pkg, gains, seed, formation, field, method)
            runs[name][0].append(ms)
            runs[name][1].append(sub)
            runs[name][2].append(rollouts[name].metrics["min_obstacle_clearance"] < 0.0)
        if other is not None and not methods:
            a, b = rollouts["this"], rollouts["other"]
            identical &= all(
                np.array_equal(getattr(a, f), getattr(b, f))
                for f in ("positions", "velocities", "controls", "substeps_per_step")
            )
    if methods:
        return {"preset": f"{formation}/{field}", "n": n, **{m: stats(*runs[m]) for m in methods}}
    out = {"preset": f"{formation}/{field}", "n": n, **stats(*runs["this"])}
    if other is not None:
        out["other"] = stats(*runs["other"])
        out["bit_identical"] = bool(identical)
    return out


#: The environments' presets of ``--actions`` (the env keywords of each).
ENV_PRESETS: dict[str, dict] = {
    "ring10": {"formation": "ring", "n_agents": 10, "field": "medium"},
    "pentagon": {"formation": "pentagon", "field": "medium"},
}
ACTION_KINDS = ("zero", "smooth", "random")
#: The smooth actions: an Ornstein–Uhlenbeck process of this stationary standard deviation
#: and correlation time (s), sampled every control step.
SMOOTH_STD = 0.5
SMOOTH_TIME = 0.5
#: The target: random actions' substeps per control step over zero actions', and the
#: rejected share of the attempts.
TARGET_RATIO = 1.3
TARGET_REJECTED = 0.03
SEED = 0


def action_stream(kind: str, shape: tuple[int, ...], steps: int, dt: float, seed: int):
    """``steps`` actions of ``shape`` (float32), the same for every build."""
    rng = np.random.default_rng(seed)
    if kind == "zero":
        return np.zeros((steps, *shape), np.float32)
    if kind == "random":
        return rng.uniform(-1.0, 1.0, (steps, *shape)).astype(np.float32)
    if kind != "smooth":
        raise SystemExit(f"error: --actions: unknown kind {kind!r} (zero, smooth, random)")
    rho = float(np.exp(-dt / SMOOTH_TIME))
    kick = SMOOTH_STD * np.sqrt(1.0 - rho * rho)
    out = np.empty((steps, *shape))
    a = rng.normal(0.0, SMOOTH_STD, shape)
    for k in range(steps):
        out[k] = a
        a = rho * a + kick * rng.normal(0.0, 1.0, shape)
    return np.clip(out, -1.0, 1.0).astype(np.float32)


def _counts(metrics: dict) -> np.ndarray:
    return np.array([metrics["substeps_total"], metrics["rejected_steps"]], dtype=float)


def envs_of(pkg: ModuleType) -> ModuleType:
    """The ``envs`` subpackage of a build."""
    return importlib.import_module(pkg.__name__ + ".envs")


def run_single(pkg: ModuleType, kw: dict, acts: np.ndarray) -> dict:
    """One env over ``len(acts)`` control steps from reset(SEED), resets on success or at
    the episode limit: accepted and rejected substeps, control steps, seconds."""
    env = envs_of(pkg).FVSAEnv(**kw)
    core = env._core
    limit = int(pkg.MAX_EPISODE_STEPS)
    core.reset(SEED)
    tot = np.zeros(2)
    ep = 0
    seconds = 0.0
    for a in acts:
        t0 = time.perf_counter()
        done = core.step(a)[2]
        seconds += time.perf_counter() - t0
        ep += 1
        if done or ep >= limit:
            tot += _counts(core.metrics())
            core.reset(None)
            ep = 0
    tot += _counts(core.metrics())
    return {"substeps": tot[0], "rejected": tot[1], "steps": len(acts), "seconds": seconds}


def run_vector(pkg: ModuleType, kw: dict, acts: np.ndarray, threads: int) -> dict:
    """The native vector env of ``acts.shape[1]`` envs over ``len(acts)`` steps from
    reset(SEED) (env i seeded SEED + i), autoreset: the same counts as ``run_single``,
    control steps counted per env (the autoreset steps, which take none, left out)."""
    envs = envs_of(pkg)
    venv = envs.FVSAVectorEnv(num_envs=acts.shape[1], threads=threads, **kw)
    core = venv._core
    venv.reset(seed=SEED)
    names = list(envs.single.METRIC_NAMES)
    cols = [names.index(k) for k in ("substeps_total", "rejected_steps")]
    prev = core.metrics_all()[:, cols]
    tot = np.zeros(2)
    steps = 0
    seconds = 0.0
    for a in acts:
        t0 = time.perf_counter()
        out = core.step(a)
        seconds += time.perf_counter() - t0
        cur = core.metrics_all()[:, cols]
        live = ~out["reset"]
        tot += (cur - prev)[live].sum(axis=0)
        steps += int(live.sum())
        prev = cur
    return {"substeps": tot[0], "rejected": tot[1], "steps": steps, "seconds": seconds}


def per_step(r: dict) -> dict:
    attempts = r["substeps"] + r["rejected"]
    return {
        "substeps_per_step": r["substeps"] / r["steps"],
        "rejected_per_step": r["rejected"] / r["steps"],
        "rejected_share": r["rejected"] / attempts if attempts else 0.0,
        "us_per_env_step": 1e6 * r["seconds"] / r["steps"],
        "control_steps": r["steps"],
    }


def measure_actions(args: argparse.Namespace, other: ModuleType | None) -> list[dict]:
    """Every preset × interface × action kind, both builds alternating."""
    kinds = [k for k in args.actions.split(",") if k]
    builds = builds_of(other, methods_of(args))
    rows = []
    for preset in [p for p in args.env_presets.split(",") if p]:
        kw = ENV_PRESETS[preset]
        probe = envs_of(fvsa_env).FVSAEnv(**kw)
        shape, dt = probe.action_space.shape, float(probe.scenario.to_dict()["sim"]["dt"])
        for iface in ("single", "vector"):
            for j, kind in enumerate(kinds):
                if iface == "single":
                    acts = action_stream(kind, shape, args.single_steps, dt, 1)
                else:
                    acts = action_stream(kind, (args.num_envs, *shape), args.vector_steps, dt, 2)
                row = {"preset": preset, "interface": iface, "actions": kind}
                for name, pkg, method in builds if j % 2 == 0 else builds[::-1]:
                    if method is not None and "@" in method:
                        raise SystemExit("error: --method NAME@TOL applies to the fields only")
                    sim = sim_of(pkg, method)
                    kwm = {**kw, "sim": sim} if sim else kw
                    if iface == "single":
                        r = run_single(pkg, kwm, acts)
                    else:
                        r = run_vector(pkg, kwm, acts, args.threads)
                    row[name] = per_step(r)
                rows.append(row)
                print_action_row(row, [b[0] for b in builds])
            verdicts(rows, preset, iface, [b[0] for b in builds])
    return rows


def methods_of(args: argparse.Namespace) -> list[str]:
    return [m for m in args.method.split(",") if m]


def print_action_row(row: dict, names: list[str]) -> None:
    def cells(r: dict) -> str:
        return (
            f"{r['substeps_per_step']:9.1f} {r['rejected_per_step']:8.2f} "
            f"{100 * r['rejected_share']:7.1f}% {r['us_per_env_step']:9.1f}"
        )

    line = f"{row['preset']:9s} {row['interface']:7s} {row['actions']:7s} "
    line += " | ".join(cells(row[name]) for name in names)
    print(line, flush=True)


def verdicts(rows: list[dict], preset: str, iface: str, names: list[str]) -> None:
    """The target's line for one preset and interface, for each build."""
    got = {r["actions"]: r for r in rows if r["preset"] == preset and r["interface"] == iface}
    if "zero" not in got or "random" not in got:
        return
    for name in names:
        z, r = got["zero"][name], got["random"][name]
        ratio = r["substeps_per_step"] / z["substeps_per_step"]
        share = r["rejected_share"]
        met = ratio <= TARGET_RATIO and share <= TARGET_REJECTED
        print(
            f"  {name:5s} random/zero substeps {ratio:.2f}x (target <= {TARGET_RATIO}x), "
            f"rejected {100 * share:.1f}% of attempts (target <= {100 * TARGET_REJECTED:g}%): "
            f"{'met' if met else 'not met'}"
        )


def summarize_methods(rows: list[dict], methods: list[str]) -> None:
    """Each method against the first over the presets: the geometric mean of the ratios of
    the mean substeps per control step and of the mean ms per episode, over all fields and
    over the contact fields."""
    if len(methods) < 2 or not rows:
        return
    base = methods[0]
    for m in methods[1:]:
        parts = []
        for key, what in (
            ("substeps_per_step_mean", "substeps/step"),
            ("ms_per_episode_mean", "ms/episode"),
            ("contact_substeps_per_step_mean", "contact fields' substeps/step"),
            ("contact_ms_per_episode_mean", "contact fields' ms/episode"),
        ):
            q = [r[m][key] / r[base][key] for r in rows if np.isfinite(r[base][key])]
            q = [x for x in q if np.isfinite(x) and x > 0]
            if q:
                parts.append(f"{what} {float(np.exp(np.mean(np.log(q)))):.2f}x")
        print(f"{m} / {base} (geometric mean over presets): " + ", ".join(parts))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--fields", type=int, default=40, help="random fields per preset")
    ap.add_argument("--presets", default="", help="comma list formation/field (default all)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--compare-with", type=Path, default=None, help="an older build's fvsa_env/ directory"
    )
    ap.add_argument(
        "--actions",
        default="",
        help="comma list of zero, smooth, random: the environments under these actions "
        "instead of the analytic closed loop",
    )
    ap.add_argument("--env-presets", default=",".join(ENV_PRESETS), help="with --actions")
    ap.add_argument("--single-steps", type=int, default=2400, help="with --actions")
    ap.add_argument("--num-envs", type=int, default=64, help="with --actions: vector env size")
    ap.add_argument("--vector-steps", type=int, default=600, help="with --actions")
    ap.add_argument("--threads", type=int, default=1, help="with --actions: vector env threads")
    ap.add_argument(
        "--sim",
        default="",
        help="KEY=VALUE,...: this build's integrator settings (sim.KEY)",
    )
    ap.add_argument(
        "--method",
        default="",
        help="comma list of integrator pairs (ark3, ark4, ark5): this build with each, "
        "alternating (default: the scenarios' own)",
    )
    ap.add_argument("--rtol", type=float, default=None, help="override sim.rtol (not --actions)")
    ap.add_argument("--atol", type=float, default=None, help="override sim.atol (not --actions)")
    args = ap.parse_args()
    for item in (x for x in args.sim.split(",") if x):
        k, _, v = item.partition("=")
        k, v = k.strip(), v.strip()
        SIM[k] = v if k in ("method", "contact_scheme") else float(v)
    SIM_OVERRIDES.update({k: v for k, v in (("rtol", args.rtol), ("atol", args.atol)) if v})
    if SIM_OVERRIDES and args.actions:
        raise SystemExit("error: --rtol and --atol apply to the fields, not to --actions")
    other = load_other(args.compare_with.resolve()) if args.compare_with else None
    methods = methods_of(args)
    if args.actions:
        cell = f"{'substeps':>9s} {'rejected':>8s} {'share':>8s} {'us/step':>9s}"
        names = [b[0] for b in builds_of(other, methods)]
        head = f"{'preset':9s} {'iface':7s} {'actions':7s} " + " | ".join([cell] * len(names))
        print(head + f"  ({', '.join(names)})")
        rows = measure_actions(args, other)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            out = {"actions": rows, "settings": {k: str(v) for k, v in vars(args).items()}}
            args.json.write_text(json.dumps(out, indent=2) + "\n")
        return
    wanted = [p for p in args.presets.split(",") if p]
    rows = []
    if methods and other is not None:
        raise SystemExit("error: --method and --compare-with: one of them without --actions")
    if methods:
        print(
            f"{'preset':18s} {'n':>3s} "
            + " | ".join(
                f"{m + ' ms/ep':>12s} {'substeps/step':>14s} {'max':>6s} {'contact':>7s} "
                f"{'substeps/step':>13s}"
                for m in methods
            )
            + "  (contact: fields entering an obstacle, and their substeps/step)"
        )
        for p, (fo, fi) in enumerate((fo, fi) for fo in FORMATIONS for fi in FIELDS):
            if wanted and f"{fo}/{fi}" not in wanted:
                continue
            r = measure(fo, fi, p, args.fields, None, methods)
            rows.append(r)
            print(
                f"{r['preset']:18s} {r['n']:3d} "
                + " | ".join(
                    f"{r[m]['ms_per_episode_median']:12.2f} {r[m]['substeps_per_step_mean']:14.1f} "
                    f"{r[m]['substeps_per_step_max']:6.0f} {r[m]['contact_fields']:7d} "
                    f"{r[m]['contact_substeps_per_step_mean']:13.1f}"
                    for m in methods
                ),
                flush=True,
            )
        summarize_methods(rows, methods)
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            out = {"fields": args.fields, "methods": methods, "rows": rows}
            args.json.write_text(json.dumps(out, indent=2) + "\n")
        return
    head = f"{'preset':18s} {'n':>3s} {'ms/episode':>11s} {'substeps/step':>14s} {'max':>6s}"
    if other is not None:
        head += (
            f" | {'other ms':>9s} {'substeps/step':>14s} {'max':>6s} {'fewer substeps':>14s}"
            f" {'speed-up':>8s} same bits"
        )
    print(head)
    for p, (fo, fi) in enumerate((fo, fi) for fo in FORMATIONS for fi in FIELDS):
        if wanted and f"{fo}/{fi}" not in wanted:
            continue
        r = measure(fo, fi, p, args.fields, other, [])
        rows.append(r)
        line = (
            f"{r['preset']:18s} {r['n']:3d} {r['ms_per_episode_median']:11.2f} "
            f"{r['substeps_per_step_mean']:14.1f} {r['substeps_per_step_max']:6.0f}"
        )
        if other is not None:
            o = r["other"]
            fewer = o["substeps_per_step_mean"] / r["substeps_per_step_mean"]
            ratio = o["ms_per_episode_median"] / r["ms_per_episode_median"]
            line += (
                f" | {o['ms_per_episode_median']:9.2f} {o['substeps_per_step_mean']:14.1f} "
                f"{o['substeps_per_step_max']:6.0f} {fewer:13.1f}x {ratio:7.2f}x "
                f"{r['bit_identical']!s:>9s}"
            )
        print(line, flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"fields": args.fields, "rows": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
