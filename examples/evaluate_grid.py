"""The benchmark over every formation × field preset (the README's main table).

Every controller plays the same evaluation fields (2_000_000 ...) of each preset, so each
comparison is paired; McNemar's exact test compares each controller with the preset's tuned
analytic law. ``all-avoid`` (ν on every robot) joins on the formations with interior robots.

    python examples/evaluate_grid.py --episodes 300 --json docs/eval_grid.json --markdown
    python examples/evaluate_grid.py --presets ring/medium,grid/dense --episodes 100
    python examples/evaluate_grid.py --presets pentagon/medium --conditions clean,noisy,realistic

``--markdown`` prints the README's table (one row per preset) after the plain one, and
``--figure PATH`` draws success per preset (with ``--conditions``: per preset and condition,
the safe rate marked on each bar).
``--from-json`` only prints the tables of an earlier run.

``--conditions A,B,...`` (names of :mod:`fvsa_env.conditions`) plays the grid under each
benchmark condition and prints, per preset, a table of controllers × conditions: the
success rate, and against the analytic law under the same condition the fields won/lost
and McNemar's p (the controllers of a condition play the same fields and the same seeds of
the noise and randomization: paired). The analytic law takes the gains tuned under each
condition where ``models/tuned_gains_<NAME>.json`` has them (``examples/sweep_gain.py
--condition NAME``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from fvsa_env.benchmark import grid as pg
from fvsa_env.conditions import CONDITIONS, split_conditions
from fvsa_env.report import format_p


def _p(p: float) -> str:
    """A p-value: two decimals from 0.01 up, else in scientific notation."""
    return f"{p:.2f}" if p >= 0.01 else format_p(p, ".1e")


def _test_cell(t: dict | None, better: bool) -> str:
    """``won/lost, p (Holm p)``, in bold where the controller does better at Holm p < 0.05."""
    if t is None:
        return "—"
    p = f"{_p(t['p_value'])} ({_p(t['p_holm'])})"
    return f"{t['won']}/{t['lost']}, " + (f"**{p}**" if better and t["p_holm"] < 0.05 else p)


def markdown(report: dict, learned: str = "learned") -> str:
    """One row per preset: success of analytic / ``learned`` / planner, the paired test of
    ``learned`` against analytic (McNemar's p, and in brackets Holm's adjustment over the
    presets), and each contact rate as analytic / learned / planner ("—" where a controller
    did not run on the preset), and the reached rate (every robot at the goal at the end,
    whatever its speed) the same way. The pentagon specialist ``ppo-dnu-pentagon`` gets a success
    column of its own where it ran; where the replanner ran, it gets one too, with the test
    of ``learned`` against it."""
    names = ("analytic", learned, "planner")
    presets = report["presets"]
    replanner = any("replanner" in e["controllers"] for e in presets.values())
    against = ("analytic", "replanner") if replanner else ("analytic",)
    tests = {b: pg.holm_across_presets(report, learned, b) for b in against}
    extra = (" | replanner",) if replanner else ()
    extra_test = (f" | {learned} vs replanner: won/lost, p (Holm)",) if replanner else ()
    head = (
        f"| preset | success: analytic | {learned} | planner | ppo-dnu-pentagon{''.join(extra)} "
        f"| {learned} vs analytic: won/lost, p (Holm){''.join(extra_test)} "
        "| obstacle contact (a / l / p) | interior contact (a / l / p) | agent contact (a / l / p) "
        "| reached (a / l / p) |"
    )
    lines = [head, "|---" * head.count(" | ") + "|---|"]
    for preset, e in presets.items():
        c = e["controllers"]

        def rate(n: str, key: str, c=c) -> str:
            return f"{100 * c[n][key]:.1f}" if n in c else "—"

        success = [rate(n, "success_rate") for n in (*names, "ppo-dnu-pentagon")]
        if replanner:
            success.append(rate("replanner", "success_rate"))
        cells = []
        for b in against:
            better = learned in c and b in c and c[learned]["success_rate"] > c[b]["success_rate"]
            cells.append(_test_cell(tests[b].get(preset), better))
        for key in (
            "obstacle_collision_rate",
            "interior_collision_rate",
            "agent_collision_rate",
            "reached_rate",
        ):
            cells.append(" / ".join(rate(n, key) for n in names))
        lines.append(f"| {preset} | " + " | ".join(success + cells) + " |")
    return "\n".join(lines)


#: the grid's controllers' colours (others take the default cycle)
COLORS = {
    "analytic": "tab:gray",
    "ppo-dnu-pentagon": "tab:orange",
    "learned": "tab:blue",
    "planner": "tab:green",
    "replanner": "tab:purple",
}


def plot(report: dict, path: Path) -> None:
    """Success per preset with 95 % Wilson intervals, one bar per controller (none where a
    controller did not run on the preset)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    presets = list(report["presets"])
    order = ("analytic", "ppo-dnu-pentagon", "learned", "replanner", "planner")
    names = [n for n in order if n in report["config"]["controllers"]]
    fig, ax = plt.subplots(figsize=(15, 3.8))
    x = np.arange(len(presets))
    w = 0.8 / len(names)
    for k, n in enumerate(names):
        runs = [report["presets"][p]["controllers"].get(n) for p in presets]
        y = np.array([np.nan if r is None else r["success_rate"] for r in runs])
        ci = np.array([[np.nan, np.nan] if r is None else r["success_ci"] for r in runs])
        ax.bar(
            x + (k - (len(names) - 1) / 2) * w,
            100 * y,
            w,
            yerr=100 * np.abs(ci.T - y),
            capsize=1.5,
            color=COLORS[n],
            label=n,
            error_kw={"lw": 0.7},
        )
    ax.set_xticks(x, [p.replace("/", "\n") for p in presets], fontsize=7)
    for b in range(4, len(presets), 4):
        ax.axvline(b - 0.5, color="k", lw=0.5, alpha=0.4)
    ax.set_ylabel("success (%), 95 % CI")
    ax.set_ylim(0, 122)
    ax.set_yticks(range(0, 101, 20))
    n_ep = report["config"]["episodes"]
    ax.set_title(
        f"success on {n_ep} held-out fields per preset (the same fields for every controller)",
        fontsize=10,
    )
    ax.legend(fontsize=8, ncol=len(names), loc="upper left", frameon=False)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _table(rows: list[list[str]]) -> list[str]:
    head, *body = rows
    return [
        "| " + " | ".join(head) + " |",
        "|---" * len(head) + "|",
        *("| " + " | ".join(r) + " |" for r in body),
    ]


def conditions_summary(report: dict) -> str:
    """The Markdown table of controllers × conditions over every preset at once: mean
    success, and the presets won and lost against analytic at p < 0.05 (the README's)."""
    return "\n".join(_table(pg.condition_summary_rows(report)))


def conditions_table(report: dict, rates: bool = False) -> str:
    """One Markdown table of (preset, controller) × conditions: the success (%) with the
    fields won/lost against analytic under that condition and McNemar's p (bold where the
    controller does better at p < 0.05); with ``rates``, the safe / reached rates (%)."""
    label = "controller: safe / reached (%)" if rates else "controller: success (%) (won/lost, p)"
    rows = [["preset", label, *report["conditions"]]]
    for preset in pg.condition_presets(report):
        if rates:
            body = pg.condition_rate_rows(report, preset)[1:]
        else:
            body = pg.condition_rows(report, preset, ".1e", emphasize=True)[1:]
        rows += [[preset, *r] for r in body]
    return "\n".join(_table(rows))


def markdown_conditions(report: dict) -> str:
    """The Markdown tables of a conditions run: :func:`conditions_summary`, then
    :func:`conditions_table` of success and of the safe / reached rates."""
    presets = pg.condition_presets(report)
    plural = "s" if len(presets) > 1 else ""
    return "\n".join(
        [
            f"**{len(presets)} preset{plural}** ({', '.join(presets)}): mean success (%); "
            "presets where the controller does better (↑) or worse (↓) than analytic at "
            "McNemar p < 0.05",
            "",
            conditions_summary(report),
            "",
            "Per preset: success (%), and won/lost against analytic, McNemar p",
            "",
            conditions_table(report),
            "",
            "Per preset: safe (no obstacle contact) / reached (at the goal at the end) (%)",
            "",
            conditions_table(report, rates=True),
        ]
    )


def plot_conditions(report: dict, path: Path) -> None:
    """One panel per preset: success under each condition, a bar per controller with its
    95 % Wilson interval, and the safe rate (no obstacle contact) as a black tick on it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    presets = pg.condition_presets(report)
    conds = list(report["conditions"])
    names = [r[0] for r in pg.condition_summary_rows(report)[1:]]
    cols = 2 if len(presets) > 1 else 1
    rows = -(-len(presets) // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(7.2 * cols, 2.9 * rows), squeeze=False, sharey=True
    )
    x = np.arange(len(conds))
    w = 0.8 / len(names)
    for ax, preset in zip(axes.flat, presets, strict=False):
        for k, n in enumerate(names):
            runs = [report["conditions"][c]["presets"].get(preset, {}) for c in conds]
            runs = [r.get("controllers", {}).get(n) for r in runs]
            y = np.array([np.nan if r is None else r["success_rate"] for r in runs])
            safe = np.array([np.nan if r is None else r["safe_rate"] for r in runs])
            ci = np.array([[np.nan, np.nan] if r is None else r["success_ci"] for r in runs])
            at = x + (k - (len(names) - 1) / 2) * w
            ax.bar(
                at,
                100 * y,
                w,
                yerr=100 * np.abs(ci.T - y),
                capsize=1.2,
                color=COLORS.get(n, f"C{k}"),
                label=n,
                error_kw={"lw": 0.6},
            )
            ax.plot(at, 100 * safe, "_", color="k", ms=5, mew=1.2)
        ax.set_title(preset, fontsize=10)
        ax.set_xticks(x, conds, fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_yticks(range(0, 101, 25))
        ax.grid(axis="y", alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("success (%), 95 % CI")
    for ax in list(axes.flat)[len(presets) :]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    handles.append(plt.Line2D([], [], color="k", marker="_", ls="", ms=8, mew=1.5))
    labels.append("safe (no obstacle contact)")
    spare = list(axes.flat)[len(presets) :]
    n_ep = report["config"]["episodes"]
    title = (
        f"success under each benchmark condition, {n_ep} held-out fields per preset "
        "(within a condition the same fields and noise seeds for every controller)"
    )
    if spare:
        spare[0].legend(handles, labels, loc="center", fontsize=9, frameon=False)
    else:
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _stamp(report: dict, t0: float, argv) -> None:
    """The run's seconds and command, in its config."""
    report["config"]["seconds"] = round(time.perf_counter() - t0, 1)
    report["config"]["command"] = "python " + " ".join(
        [Path(sys.argv[0]).as_posix(), *(argv or sys.argv[1:])]
    )


def _write_json(report: dict, path: Path) -> None:
    from fvsa_env.report import json_safe

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(json_safe(report), indent=1) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--presets", default=",".join(pg.PRESETS))
    ap.add_argument("--controllers", default=",".join(pg.CONTROLLERS))
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument(
        "--no-all-avoid",
        action="store_true",
        help="do not add all-avoid on the formations with interior robots",
    )
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="let SB3 checkpoints that need their pickles load with pickle, which runs any "
        "code the file holds: only for checkpoints you trust",
    )
    ap.add_argument("--markdown", action="store_true")
    ap.add_argument(
        "--learned", default="learned", help="the learned controller of the markdown table"
    )
    ap.add_argument("--figure", type=Path, default=None, help="bar chart of success per preset")
    ap.add_argument(
        "--conditions",
        default=None,
        metavar="A,B,...",
        help="benchmark conditions (" + ", ".join(CONDITIONS) + "): the table of "
        "controllers x conditions for each preset",
    )
    ap.add_argument(
        "--from-json",
        type=Path,
        nargs="+",
        default=None,
        help="print (and with --json write) the tables of earlier runs, merged: runs of the "
        "same fields with different controllers",
    )
    args = ap.parse_args(argv)
    if args.conditions is not None or (
        args.from_json is not None and "conditions" in json.loads(args.from_json[0].read_text())
    ):
        return _conditions_main(args, argv)
    if args.from_json is not None:
        report = pg.merge([json.loads(p.read_text()) for p in args.from_json])
        if args.json is not None:
            args.json.write_text(json.dumps(report, indent=1) + "\n")
    else:
        t0 = time.perf_counter()
        report = pg.run_grid(
            args.presets.split(","),
            args.controllers.split(","),
            episodes=args.episodes,
            threads=args.threads,
            all_avoid_where_interior=not args.no_all_avoid,
            log=lambda text: print(text, flush=True),
            trust_checkpoints=args.trust_checkpoint,
        )
        _stamp(report, t0, argv)
        if args.json is not None:
            _write_json(report, args.json)
    print(pg.format_grid(report))
    if args.figure is not None:
        plot(report, args.figure)
    if args.markdown:
        print()
        print(markdown(report, args.learned))
    return 0


def _conditions_main(args: argparse.Namespace, argv) -> int:
    """``--conditions``: the grid under each condition, the tables controllers ×
    conditions (or those of earlier runs, with ``--from-json``)."""
    if args.from_json is not None:
        report = pg.merge_conditions([json.loads(p.read_text()) for p in args.from_json])
    else:
        t0 = time.perf_counter()
        report = pg.run_conditions(
            args.presets.split(","),
            args.controllers.split(","),
            split_conditions(args.conditions),
            episodes=args.episodes,
            threads=args.threads,
            all_avoid_where_interior=not args.no_all_avoid,
            log=lambda text: print(text + "\n", flush=True),
            trust_checkpoints=args.trust_checkpoint,
        )
        _stamp(report, t0, argv)
    if args.json is not None:
        _write_json(report, args.json)
    print(pg.format_conditions(report))
    if args.figure is not None:
        plot_conditions(report, args.figure)
    if args.markdown:
        print()
        print(markdown_conditions(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
