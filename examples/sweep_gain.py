"""Tune the analytic baseline: sweep nu_gain g (and alpha = b) on the VALIDATION fields.

The learned residual is judged against the best analytic law, not against the paper's g = 1
(that would prove nothing). For each (formation, field) preset this plays every gain on the
validation seeds 1_000_000 ... (never the evaluation seeds 2_000_000 ...), picks the
(g, alpha = b) with the highest success rate (ties: fewer obstacle contacts, then smaller g),
and writes ``fvsa_env/models/tuned_gains.json`` (read by ``evaluate``'s ``analytic``) and the
curves to ``docs/figures/gain_sweep.png`` and ``out/sweep/gain_sweep.csv``.

    python examples/sweep_gain.py                       # the documented sweep (~6 min, 2 cores)
    python examples/sweep_gain.py --episodes 50 --presets pentagon/medium   # quick look
    python examples/sweep_gain.py --condition sensing-5m --presets pentagon/medium

``--condition NAME`` (a benchmark condition of :mod:`fvsa_env.conditions`) sweeps under that
condition's env keywords and writes ``fvsa_env/models/tuned_gains_<NAME>.json`` instead (the
clean table is left alone; ``clean`` is the clean table itself), with the curves in
``out/sweep/<NAME>/``: ``evaluate --condition NAME`` and ``evaluate_grid.py --conditions``
give the analytic law those gains (the engine does not embed them: no rebuild).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

from fvsa_env import benchmark as ev
from fvsa_env.conditions import CLEAN, CONDITIONS
from fvsa_env.gains import condition_gains_file

GAINS = [0.0, 1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 50.0, 100.0, 200.0]
ALPHAS = [0.5, 1.0, 2.0]
PRESETS = ["pentagon/sparse", "pentagon/medium", "pentagon/dense", "pentagon/gap", "ring/medium"]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--episodes", type=int, default=150)
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--gains", default=",".join(map(str, GAINS)))
    ap.add_argument("--alphas", default=",".join(map(str, ALPHAS)))
    ap.add_argument(
        "--condition",
        choices=list(CONDITIONS),
        default=None,
        metavar="NAME",
        help="sweep under this benchmark condition (" + ", ".join(CONDITIONS) + ")",
    )
    ap.add_argument("--out", type=Path, default=None, help="the CSV's folder (out/sweep)")
    ap.add_argument(
        "--write",
        type=Path,
        default=None,
        help="tuned gains JSON to write (models/tuned_gains.json; with --condition NAME, "
        "models/tuned_gains_NAME.json)",
    )
    ap.add_argument(
        "--figure",
        type=Path,
        default=None,
        help="the curves (docs/figures/gain_sweep.png; with --condition NAME, "
        "out/sweep/NAME/gain_sweep.png)",
    )
    args = ap.parse_args()
    cond = args.condition if args.condition != CLEAN else None
    env_kwargs = {} if cond is None else CONDITIONS[cond].kwargs()
    write = args.write or condition_gains_file(args.condition or CLEAN)
    out = args.out or Path("out/sweep") / (cond or "")
    figure = args.figure or (
        Path("docs/figures/gain_sweep.png") if cond is None else out / "gain_sweep.png"
    )
    gains = [float(g) for g in args.gains.split(",")]
    alphas = [float(a) for a in args.alphas.split(",")]
    seed0 = ev.VALIDATION_SEEDS[0]
    rows = []
    table = json.loads(write.read_text()) if write.exists() else {}
    for preset in args.presets.split(","):
        formation, field = preset.split("/")
        t0 = time.perf_counter()
        for a in alphas:
            for g in gains:
                c = ev.Controller("analytic", {"nu_gain": g, "alpha": a, "b": a})
                recs = ev.run_episodes(
                    c,
                    range(seed0, seed0 + args.episodes),
                    {"formation": formation, "field": field, **env_kwargs},
                )
                s = ev.summarize(recs, n_boot=200)
                rows.append(
                    {
                        "preset": preset,
                        "nu_gain": g,
                        "alpha": a,
                        "b": a,
                        "episodes": len(recs),
                        "success_rate": s["success_rate"],
                        "success_lo": s["success_ci"][0],
                        "success_hi": s["success_ci"][1],
                        "obstacle_collision_rate": s["obstacle_collision_rate"],
                        "agent_collision_rate": s["agent_collision_rate"],
                        "converged_rate": s["converged_rate"],
                    }
                )
                print(
                    f"{preset:18s} alpha=b={a:<4} g={g:<6} success={s['success_rate']:.3f} "
                    f"obstacle={s['obstacle_collision_rate']:.3f} converged={s['converged_rate']:.3f}",
                    flush=True,
                )
        mine = [r for r in rows if r["preset"] == preset]
        best = max(
            mine, key=lambda r: (r["success_rate"], -r["obstacle_collision_rate"], -r["nu_gain"])
        )
        table[preset] = {
            "nu_gain": best["nu_gain"],
            "alpha": best["alpha"],
            "b": best["b"],
            "validation_success_rate": best["success_rate"],
            "validation_episodes": best["episodes"],
            "validation_seeds": [seed0, seed0 + args.episodes - 1],
            "sweep": {"gains": gains, "alpha_eq_b": alphas},
            "command": "python " + " ".join(sys.argv),
        }
        if cond is not None:
            table[preset]["condition"] = cond
            table[preset]["condition_env_kwargs"] = env_kwargs
        print(
            f"-> {preset}: best g={best['nu_gain']} alpha=b={best['alpha']} ({time.perf_counter() - t0:.0f} s)"
        )
    if "pentagon/medium" in table and cond is None:  # (a condition's table has no fallback)
        table["default"] = {k: table["pentagon/medium"][k] for k in ("nu_gain", "alpha", "b")}
    write.parent.mkdir(parents=True, exist_ok=True)
    write.write_text(json.dumps(table, indent=2) + "\n")
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "gain_sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    plot(rows, figure)
    print(f"wrote {write}, {out / 'gain_sweep.csv'}, {figure}")
    if write.resolve() == ev.TUNED_GAINS.resolve():
        print(
            "the engine embeds this table at build time: rebuild it (make build) to use the new gains"
        )


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    presets = sorted({r["preset"] for r in rows}, key=[r["preset"] for r in rows].index)
    cols = min(4, len(presets))
    nrows = -(-len(presets) // cols)
    fig, axes = plt.subplots(
        nrows, cols, figsize=(3.6 * cols, 3.0 * nrows), squeeze=False, sharex=True, sharey=True
    )
    for ax in axes.flat[len(presets) :]:
        ax.set_visible(False)
    for ax, p in zip(axes.flat, presets, strict=False):
        for a in sorted({r["alpha"] for r in rows if r["preset"] == p}):
            rs = sorted(
                (r for r in rows if r["preset"] == p and r["alpha"] == a),
                key=lambda r: r["nu_gain"],
            )
            x = [max(r["nu_gain"], 0.3) for r in rs]
            y = [r["success_rate"] for r in rs]
            lo = [r["success_rate"] - r["success_lo"] for r in rs]
            hi = [r["success_hi"] - r["success_rate"] for r in rs]
            ax.errorbar(x, y, yerr=[lo, hi], marker="o", ms=3, capsize=2, label=f"alpha=b={a}")
        ax.set_xscale("log")
        ticks = sorted({max(r["nu_gain"], 0.3) for r in rows if r["preset"] == p})
        ax.set_xticks(ticks, [f"{t:g}" if t > 0.3 else "0" for t in ticks], fontsize=7)
        ax.minorticks_off()
        ax.set_title(p, fontsize=9)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("nu_gain g (0 plotted at 0.3)")
    for row in axes:
        row[0].set_ylabel("success (validation)")
    axes.flat[0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
