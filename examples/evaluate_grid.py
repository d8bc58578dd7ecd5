"""The benchmark over every formation × field preset (the README's main table).

Every controller plays the same evaluation fields (2_000_000 ...) of each preset, so each
comparison is paired; McNemar's exact test compares each controller with the preset's tuned
analytic law. ``all-avoid`` (ν on every robot) joins on the formations with interior robots.

    python examples/evaluate_grid.py --episodes 300 --json docs/eval_grid.json --markdown
    python examples/evaluate_grid.py --presets ring/medium,grid/dense --episodes 100
    python examples/evaluate_grid.py --presets pentagon/medium --conditions clean,noisy,realistic

``--markdown`` prints the README's table (one row per preset) after the plain one.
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


def markdown(report: dict, learned: str = "learned") -> str:
    """One row per preset: success of analytic / ``learned`` / planner, the paired test of
    ``learned`` against analytic, and each contact rate as analytic / learned / planner
    ("—" where a controller did not run on the preset). The pentagon specialist
    ``ppo-dnu-pentagon`` gets a success column of its own where it ran."""
    names = ("analytic", learned, "planner")
    lines = [
        f"| preset | success: analytic | {learned} | planner | ppo-dnu-pentagon "
        f"| {learned} vs analytic: won/lost, p "
        "| obstacle contact (a / l / p) | interior contact (a / l / p) | agent contact (a / l / p) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for preset, e in report["presets"].items():
        c = e["controllers"]

        def rate(n: str, key: str, c=c) -> str:
            return f"{100 * c[n][key]:.1f}" if n in c else "—"

        t = next((x for x in e["paired"] if {x["a"], x["b"]} == {"analytic", learned}), None)
        test = "—"
        if t is not None:
            won = t["only_b_succeeds"] if t["b"] == learned else t["only_a_succeeds"]
            lost = t["only_a_succeeds"] if t["b"] == learned else t["only_b_succeeds"]
            better = c[learned]["success_rate"] > c["analytic"]["success_rate"]
            p = format_p(t["p_value"], ".1e")
            test = f"{won}/{lost}, " + (f"**{p}**" if better and t["p_value"] < 0.05 else p)
        cells = [rate(n, "success_rate") for n in (*names, "ppo-dnu-pentagon")]
        for key in ("obstacle_collision_rate", "interior_collision_rate", "agent_collision_rate"):
            cells.append(" / ".join(rate(n, key) for n in names))
        lines.append(f"| {preset} | " + " | ".join(cells[:4] + [test] + cells[4:]) + " |")
    return "\n".join(lines)


def plot(report: dict, path: Path) -> None:
    """Success per preset with 95 % Wilson intervals, one bar per controller (none where a
    controller did not run on the preset)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    presets = list(report["presets"])
    order = ("analytic", "ppo-dnu-pentagon", "learned", "planner")
    names = [n for n in order if n in report["config"]["controllers"]]
    colors = {
        "analytic": "tab:gray",
        "ppo-dnu-pentagon": "tab:orange",
        "learned": "tab:blue",
        "planner": "tab:green",
    }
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
            color=colors[n],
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
    ax.legend(fontsize=8, ncol=4, loc="upper left", frameon=False)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def markdown_conditions(report: dict) -> str:
    """Per preset, a Markdown table of controllers × conditions: success (%), and against
    analytic under that condition the fields won/lost and McNemar's p (bold where the
    controller does better at p < 0.05)."""
    out: list[str] = []
    for preset in pg.condition_presets(report):
        head, *rows = pg.condition_rows(report, preset, ".1e", emphasize=True)
        out += [f"**{preset}**: success (%), and won/lost against analytic, McNemar p", ""]
        out += ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
        out += ["| " + " | ".join(r) + " |" for r in rows]
        out.append("")
    return "\n".join(out).rstrip()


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
    if args.figure is not None:
        raise SystemExit("--figure: not with --conditions (the tables and the JSON hold it)")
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
    if args.markdown:
        print()
        print(markdown_conditions(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
