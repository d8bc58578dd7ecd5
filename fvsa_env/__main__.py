"""Command line: ``python -m fvsa_env <command> ...`` (also installed as ``fvsa-env``).

Commands
--------
``simulate SCENARIO [--controller NAME] [--duration S] [--dt S] [--out rollout.npz]
[--json metrics.json] [--plot figure.png]``
    Simulate a scenario file (TOML or JSON) with the analytic law, or with any controller
    (``--controller learned``, see ``evaluate --help``), and print its metrics as a table.
    ``--out`` writes the rollout (:meth:`fvsa_env.Rollout.save`), ``--json`` the metrics,
    ``--plot`` the three-panel figure (needs matplotlib).

``evaluate [--controllers A,B,...] [--scenario FILE ...] [--field F] [--formation F] ...``
    Benchmark controllers on randomized obstacle fields of a preset (or on scenario files)
    and print the table; ``--help`` lists every controller name.

Exit codes: 0 success; 2 any failure — bad input (an invalid scenario: the message names the
key), an unreadable or unwritable file, a full disk, bad arguments — printed as one line
``error: <message>`` on stderr (control characters escaped), never a traceback. Output paths
are checked before the run starts, and every file is written atomically (a temporary file,
then a rename): a failed write leaves an existing file as it was. 130: interrupted.

The metrics JSON
----------------
``{"scenario": path, "name": ..., "duration": s, "dt": s, "metrics": {...},
"null_means": {key: meaning}}``. JSON has no infinity, so every non-finite number is
written as ``null``; ``null_means`` says what each null stands for (a clearance of +inf:
no obstacle; ``time_to_converge`` null: never converged).

Adding a command
----------------
Write ``add_arguments(parser)`` and ``run(args) -> int`` and register them::

    register(Command("evaluate", "benchmark controllers", add_arguments, run))

``main`` builds one sub-parser per registered command. A command raises ``ValueError``
or ``TypeError`` for bad input (or :class:`CLIError` with its own exit code); ``main``
turns those into ``error: ...`` and exit code 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

__all__ = [
    "CLIError",
    "Command",
    "COMMANDS",
    "bounded_int",
    "build_parser",
    "error_line",
    "main",
    "register",
]

#: Largest ``evaluate --episodes`` (fields per controller).
MAX_EPISODES = 1_000_000


class CLIError(Exception):
    """A user-facing failure: ``main`` prints ``error: <message>`` and returns ``code``."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C raises ``KeyboardInterrupt``, so the same cleanup runs
    (partial results kept, temporary files removed); the exit code is then 143."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Terminated()


@dataclass(frozen=True)
class Command:
    """One sub-command: its name, a one-line help, and its two hooks."""

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    description: str | None = None


#: Registered commands, in the order they are listed by ``--help``.
COMMANDS: dict[str, Command] = {}


def register(command: Command) -> Command:
    """Add (or replace) a sub-command."""
    COMMANDS[command.name] = command
    return command


# ---------------------------------------------------------------------------- helpers


def bounded_int(lo: int, hi: int) -> Callable[[str], int]:
    """An argparse type: an int in [lo, hi] (the message names the bound)."""

    def parse(text: str) -> int:
        try:
            x = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if not lo <= x <= hi:
            raise argparse.ArgumentTypeError(f"must be in [{lo}, {hi}], got {text}")
        return x

    parse.__name__ = "int"
    return parse


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line (``error: ...``, exit 2)."""

    def error(self, message: str) -> NoReturn:
        raise CLIError(f"{self.prog}: {message}")


def error_line(e: BaseException) -> str:
    """The one line ``main`` prints for a failure: ``error: <message>``, control characters
    and newlines escaped (a file name or a scenario name cannot drive the terminal)."""
    from ._io import printable

    if isinstance(e, CLIError):
        msg = str(e)
    elif isinstance(e, OSError) and e.strerror and e.filename:
        msg = f"{e.filename}: {e.strerror}"
    elif isinstance(e, MemoryError):
        msg = f"out of memory{': ' + str(e) if str(e) else ''}"
    elif isinstance(e, (ValueError, TypeError, OSError, OverflowError)):
        msg = str(e) or type(e).__name__
    else:
        msg = f"{type(e).__name__}: {e}"
    return "error: " + printable(msg)


def _positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (x > 0.0 and x < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return x


def load_scenario(path: str | Path):
    """Load a scenario file, or a shipped scenario by name (``fig3``); a missing or
    unreadable file is a :class:`CLIError` (code 2) naming it."""
    from .scenario import Scenario

    try:
        return Scenario.load(path)
    except FileNotFoundError as e:
        raise CLIError(str(e)) from None


def scenario_file(path: str | Path) -> Path:
    """The file a SCENARIO argument names (a shipped scenario's for a bare name)."""
    from .scenario import _scenario_path

    try:
        return _scenario_path(path)
    except FileNotFoundError:
        return Path(path)


def metrics_document(rollout, scenario_path: str | Path | None = None) -> dict:
    """The JSON document written by ``simulate --json`` (see the module docstring)."""
    from .report import json_safe, null_notes

    d = rollout.scenario.to_dict()
    doc = {
        "scenario": None if scenario_path is None else str(scenario_path),
        "name": d.get("name", ""),
        "n": int(rollout.positions.shape[1]),
        "coleaders": [int(i) for i in rollout.coleaders],
        "duration": float(rollout.t[-1]),
        "dt": float(rollout.t[1] - rollout.t[0]) if len(rollout.t) > 1 else float(d["sim"]["dt"]),
        "substeps": int(rollout.substeps),
        "metrics": json_safe(rollout.metrics),
        "null_means": null_notes(rollout.metrics),
    }
    return doc


# ---------------------------------------------------------------------------- simulate


def _shipped_scenarios() -> str:
    """The shipped scenarios' names, short ones where they have one (``fig3``)."""
    from . import scenarios

    short = {v: k for k, v in scenarios.aliases().items()}
    return ", ".join(short.get(s, s) for s in scenarios.names())


#: The help of --trust-checkpoint (evaluate and simulate).
TRUST_HELP = (
    "load SB3 checkpoints that need their pickles (a custom policy class) with pickle, which "
    "runs any code the file holds: only for checkpoints you trust (without it, checkpoints "
    "are rebuilt from their description and read as tensors only)"
)


def _simulate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenario",
        metavar="SCENARIO",
        help="scenario file (.toml or .json), or a shipped scenario by name "
        f"(fvsa_env.scenarios: {_shipped_scenarios()})",
    )
    p.add_argument(
        "--controller",
        metavar="NAME",
        default=None,
        help="play the scenario with this controller (any name of evaluate --controllers, "
        "e.g. learned, planner, module:callable); default: the scenario's analytic law",
    )
    p.add_argument(
        "--duration", type=_positive_float, metavar="S", help="override sim.duration (s)"
    )
    p.add_argument("--dt", type=_positive_float, metavar="S", help="override sim.dt (s)")
    p.add_argument("--out", metavar="ROLLOUT.npz", help="write the rollout arrays (.npz)")
    p.add_argument(
        "--json",
        metavar="METRICS.json",
        help="write the metrics as JSON (non-finite numbers as null, see null_means)",
    )
    p.add_argument("--plot", metavar="FIGURE.png", help="draw the rollout (needs matplotlib)")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="write outputs that are symlinks (through them, to the file they name) or "
        "read-only files (replaced), refused otherwise",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="do not print the table")
    p.add_argument("--trust-checkpoint", action="store_true", help=TRUST_HELP)


def _simulate_run(args: argparse.Namespace) -> int:
    from ._io import check_distinct, check_output, printable, write_text
    from .report import format_metrics
    from .scenario import simulate

    scenario = load_scenario(args.scenario)
    outputs = []
    if args.out:  # Rollout.save appends .npz to any other name
        out = Path(args.out)
        outputs.append(("--out", out if out.suffix == ".npz" else out.with_name(out.name + ".npz")))
    outputs += [
        (f"--{flag}", getattr(args, flag)) for flag in ("json", "plot") if getattr(args, flag)
    ]
    check_distinct(outputs, [("the scenario", scenario_file(args.scenario))])
    for flag, path in outputs:  # the names written, so --out's with its .npz
        check_output(path, flag, args.overwrite)
    if args.controller is None:
        rollout = simulate(scenario, duration=args.duration, dt=args.dt)
    else:
        _require(EVALUATE_NEEDS, "rl", "simulate --controller")
        from .controllers.rollout import simulate as simulate_with

        rollout = simulate_with(
            scenario,
            args.controller,
            duration=args.duration,
            dt=args.dt,
            trust=args.trust_checkpoint,
        )

    written = []
    if args.out:
        out = Path(args.out)
        rollout.save(out, overwrite=args.overwrite)
        written.append(f"rollout  {out}")
    if args.json:
        jp = Path(args.json)
        doc = metrics_document(rollout, args.scenario)
        write_text(jp, json.dumps(doc, indent=2, allow_nan=False) + "\n", args.overwrite)
        written.append(f"metrics  {jp}")
    if args.plot:
        try:
            from .plotting import plot_rollout
        except ImportError as e:  # pragma: no cover - matplotlib missing
            raise CLIError(f"--plot needs matplotlib (pip install 'fvsa-env[plot]'): {e}") from None
        plot_rollout(rollout, args.plot, overwrite=args.overwrite)
        written.append(f"figure   {args.plot}")

    if not args.quiet:
        d = scenario.to_dict()
        name = d.get("name", "")
        dt = rollout.t[1] - rollout.t[0] if len(rollout.t) > 1 else d["sim"]["dt"]
        print(
            f"scenario   {printable(str(args.scenario))}"
            + (f"  ({printable(name)})" if name else "")
        )
        print(
            f"agents     {scenario.n}, co-leaders {[int(i) for i in rollout.coleaders]}, "
            f"obstacles {len(d['obstacles'])}, nu_gain {d['controller']['nu_gain']:g}, "
            f"avoid {d['controller']['avoid']}"
        )
        if args.controller is not None:
            print(f"controller {printable(rollout.extra['description'])}")
        print(
            f"time       {rollout.t[-1]:g} s in {len(rollout.t) - 1} steps of {dt:g} s "
            f"({rollout.substeps} integrator substeps)"
        )
        print()
        print(format_metrics(rollout.metrics))
        if written:
            print()
            for w in written:
                print(f"wrote {printable(w)}")
    return 0


register(
    Command(
        "simulate",
        "simulate one scenario file and print its metrics",
        _simulate_arguments,
        _simulate_run,
        description=(
            "Simulate SCENARIO (TOML or JSON) with the analytic FVSA law, or with "
            "--controller NAME (any controller of evaluate), and print the metrics. A "
            "controller plays the scenario as one env episode: it ends early when every "
            "agent is at its goal, and its controls are not recorded. In --json output non-finite numbers are null (a +inf clearance: no "
            "obstacle; a null time_to_converge: never converged); 'null_means' says which."
        ),
    )
)


# ---------------------------------------------------------------------------- main


def _preset(text: str):
    """A preset argument: a name, or a JSON object of preset parameters."""
    if text.lstrip().startswith("{"):
        try:
            value = json.loads(text)
        except json.JSONDecodeError as e:
            raise argparse.ArgumentTypeError(f"not a JSON object: {e}") from None
        if not isinstance(value, dict):
            raise argparse.ArgumentTypeError("expected a JSON object")
        return value
    return text


def _controllers_epilog() -> str:
    from .controllers import CONTROLLERS, DEPRECATED

    width = max(len(k) for k in [*CONTROLLERS, *DEPRECATED])
    lines = [f"  {k:{width}s}  {v}" for k, v in CONTROLLERS.items()]
    old = [
        f"  {k:{width}s}  the old name of {v}, still accepted (a DeprecationWarning)"
        for k, v in DEPRECATED.items()
    ]
    return "controllers (one line each):\n" + "\n".join(lines + old)


def _evaluate_arguments(p: argparse.ArgumentParser) -> None:
    from .benchmark.runner import DEFAULT_CONTROLLERS, EVALUATION_SEED
    from .conditions import CONDITIONS, describe_kwargs

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = _controllers_epilog()
    p.add_argument(
        "--controllers",
        default=",".join(DEFAULT_CONTROLLERS),
        help="comma-separated controller names, listed below (default: %(default)s)",
    )
    p.add_argument(
        "--scenario",
        metavar="FILE",
        nargs="+",
        action="extend",
        default=None,
        help="play these scenario files (TOML or JSON) instead of random fields, each once "
        "per controller at its own gains, dt and duration (--episodes, --seed, --field, "
        "--formation and --n-agents then do not apply)",
    )
    p.add_argument(
        "--episodes",
        type=bounded_int(1, MAX_EPISODES),
        default=300,
        help="fields per controller (default: %(default)s)",
    )
    p.add_argument(
        "--seed",
        type=bounded_int(0, 2**63 - 1),
        default=EVALUATION_SEED,
        help="first field seed (default: %(default)s)",
    )
    p.add_argument(
        "--field",
        type=_preset,
        default="medium",
        help="field preset, or a JSON object of its parameters, e.g. "
        '\'{"preset": "dense", "n_obstacles": 9}\' (default: %(default)s)',
    )
    p.add_argument(
        "--formation",
        type=_preset,
        default="pentagon",
        help="formation preset, or a JSON object of its parameters (default: %(default)s)",
    )
    p.add_argument(
        "--n-agents",
        type=bounded_int(2, 100_000),
        default=None,
        help="agents, for presets that take n",
    )
    p.add_argument(
        "--num-envs",
        type=bounded_int(1, 65_536),
        default=64,
        help="native vector env size (default: %(default)s)",
    )
    p.add_argument(
        "--threads", type=bounded_int(0, 1024), default=0, help="engine threads (0 = all cores)"
    )
    p.add_argument(
        "--max-episode-steps",
        type=bounded_int(1, 10_000_000),
        default=None,
        help="time limit in steps (default: 600 = 30 s; with --scenario, each scenario's duration)",
    )
    p.add_argument("--json", type=Path, default=None, help="write the summary JSON here")
    p.add_argument(
        "--csv", type=Path, default=None, help="write one row per episode and controller here"
    )
    p.add_argument(
        "--plots",
        type=Path,
        default=None,
        metavar="DIR",
        help="write the plots (rates.png, clearance_hist.png, fields_grid.png) into DIR",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="OUT",
        help="the run's directory: OUT/results.json, OUT/episodes.csv (streamed: a row per "
        "episode as it ends) and the plots; a directory that is not empty is refused unless "
        "--resume or --overwrite",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the interrupted run in --out OUT (the same command): its episodes are "
        "kept, the others played; the final files are those of an uninterrupted run",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an earlier run in --out OUT (its files only: others stay), and write "
        "outputs that are symlinks (through them) or read-only files (replaced), refused "
        "otherwise",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="shard the fields over Ray tasks: local (start one here), auto, or host:port",
    )
    p.add_argument(
        "--ray-cpus", type=int, default=None, help="CPUs of the --ray local instance (all)"
    )
    p.add_argument("--trust-checkpoint", action="store_true", help=TRUST_HELP)
    p.add_argument(
        "--condition",
        choices=list(CONDITIONS),
        default=None,
        metavar="NAME",
        help="a benchmark condition, whose env keywords every controller gets alike (the "
        "analytic law on the gains tuned under it, models/tuned_gains_NAME.json, where there "
        "are); recorded in the JSON and CSV: "
        + "; ".join(f"{c.name}: {describe_kwargs(c.env_kwargs)}" for c in CONDITIONS.values()),
    )


#: What ``evaluate`` imports beyond numpy (all in the ``rl`` extra).
EVALUATE_NEEDS = ("gymnasium", "scipy", "stable_baselines3")


def _require(modules: Sequence[str], extra: str, command: str) -> None:
    """A CLIError naming the missing modules and the extra that brings them."""
    import importlib.util

    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise CLIError(f"{command} needs {', '.join(missing)}: pip install 'fvsa-env[{extra}]'")


def _run_dir(args: argparse.Namespace, plot_files: Sequence[str]):
    """The :class:`~fvsa_env.benchmark.rundir.RunDir` of ``--out`` (None without it)."""
    from .benchmark.rundir import EPISODES, RESULTS, RunDir, scenario_digest
    from .scenario import Scenario

    if args.out is None:
        if args.resume:
            raise CLIError("--resume: needs --out DIR, the directory of the run to continue")
        return None
    files = args.scenario or []
    arguments = {
        "controllers": args.controllers,
        "scenario": [str(f) for f in files] or None,
        "scenario_digests": [scenario_digest(Scenario.load(f).to_text("json")) for f in files]
        or None,
        "episodes": None if files else args.episodes,
        "seed": args.seed,
        "field": None if files else args.field,
        "formation": None if files else args.formation,
        "n_agents": None if files else args.n_agents,
        "num_envs": args.num_envs,
        "max_episode_steps": args.max_episode_steps,
        "condition": args.condition,
    }
    names = [RESULTS, EPISODES, *plot_files]
    return RunDir(args.out, arguments, names, resume=args.resume, overwrite=args.overwrite)


def _interrupted(e: KeyboardInterrupt, run: Any, total: int) -> CLIError:
    """The one line an interrupted evaluate ends with, and its exit code (128 + signal)."""
    from ._io import printable
    from .benchmark.rundir import EPISODES

    code = 143 if isinstance(e, _Terminated) else 130
    what = "interrupted" + (" (SIGTERM)" if code == 143 else "")
    if run is None:
        return CLIError(what, code)
    kept = run.episodes
    if kept == 0:
        gone = f" ({printable(str(run.path))} removed)" if not run.path.exists() else ""
        return CLIError(f"{what} before any episode ended: nothing kept{gone}", code)
    return CLIError(
        f"{what}: kept {kept} of {total} episodes in "
        f"{printable(str(run.path / EPISODES))}; the same command with --resume "
        "continues the run",
        code,
    )


def _evaluate_run(args: argparse.Namespace) -> int:
    _require(EVALUATE_NEEDS, "rl", "evaluate")
    from . import benchmark as ev
    from ._io import check_distinct, check_output, printable
    from .benchmark.rundir import EPISODES, RESULTS

    run = _run_dir(args, ev.PLOT_FILES)
    json_path, csv_path, plots = args.json, args.csv, args.plots
    if args.out is not None:
        json_path = json_path or args.out / RESULTS
        csv_path = csv_path or args.out / EPISODES
        plots = plots or args.out
    # every output is checked before the run, so a bad path does not cost the results
    outputs = [(f, p) for f, p in (("--json", json_path), ("--csv", csv_path)) if p]
    if plots:  # every file the plots write, not only the folder
        outputs += [("--plots", Path(plots) / name) for name in ev.PLOT_FILES]
    check_distinct(outputs)
    for flag, path in outputs:
        check_output(path, flag, args.overwrite)
    controllers = ev.split_controllers(args.controllers)
    total = (len(args.scenario) if args.scenario else args.episodes) * len(controllers)
    try:
        if run is not None:
            run.check()
            if run.resumed:
                print(
                    f"resuming the run in {printable(str(run.path))}: {len(run.kept)} of {total} "
                    "episodes kept",
                    file=sys.stderr,
                )
        report = ev.evaluate(
            controllers=controllers,
            episodes=args.episodes,
            seed=args.seed,
            field=args.field,
            formation=args.formation,
            n_agents=args.n_agents,
            num_envs=args.num_envs,
            threads=args.threads,
            max_episode_steps=args.max_episode_steps,
            progress=not args.no_progress,
            ray=args.ray,
            ray_cpus=args.ray_cpus,
            scenarios=args.scenario,
            kept=run.kept if run is not None else (),
            on_record=run.write if run is not None else None,
            trust_checkpoints=args.trust_checkpoint,
            condition=args.condition,
        )
        if run is not None:
            run.close()
        print(printable(ev.format_report(report), keep_newlines=True))
        played = ", ".join(f"{printable(k)} {v:.1f} s" for k, v in report["seconds"].items())
        print(f"\ntime: {played}")
        if json_path:
            ev.write_json(report, json_path, args.overwrite)
            print(f"wrote {printable(str(json_path))}")
        if csv_path:
            ev.write_csv(report, csv_path, args.overwrite)
            print(f"wrote {printable(str(csv_path))}")
        if run is not None and Path(csv_path) != run.path / EPISODES:
            ev.write_csv(report, run.path / EPISODES)  # the run's own, in order too
        if plots:
            for f in ev.make_plots(
                report, plots, overwrite=args.overwrite, trust_checkpoints=args.trust_checkpoint
            ):
                print(f"wrote {printable(str(f))}")
    except KeyboardInterrupt as e:
        if run is not None:
            run.abandon()
        raise _interrupted(e, run, total) from None
    except BaseException:
        if run is not None:
            run.abandon()
        raise
    if run is not None:
        run.finish()
    return 0


register(
    Command(
        "evaluate",
        "benchmark controllers on random fields or scenario files",
        _evaluate_arguments,
        _evaluate_run,
    )
)


def _register_serve() -> None:
    from . import server

    register(
        Command(
            "serve",
            "serve FVSA environments over dm_env_rpc (gRPC) until Ctrl-C",
            server.add_arguments,
            server.run,
        )
    )


_register_serve()


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with one sub-parser per registered command."""
    from . import __version__

    parser = _Parser(
        prog="fvsa-env",
        description="Flexible virtual structure (FVSA) formation control. Commands: "
        + "; ".join(f"{c.name}: {c.help}" for c in COMMANDS.values())
        + ". `fvsa-env COMMAND --help` for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for cmd in COMMANDS.values():
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.description or cmd.help)
        cmd.add_arguments(p)
        p.set_defaults(_run=cmd.run)
    return parser


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as the CLI prints it: one line, ``warning: <message>``, on stderr."""
    from ._io import printable

    print(f"warning: {printable(str(message))}", file=sys.stderr if file is None else file)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad input, 130 Ctrl-C, 143
    SIGTERM). Warnings print as one line each, ``warning: <message>``."""
    import warnings

    with warnings.catch_warnings():  # restored on return (main runs inside tests too)
        warnings.showwarning = _warning_line
        return _main(argv)


def _main(argv: Sequence[str] | None = None) -> int:
    import signal
    import threading

    parser = build_parser()
    # SIGTERM stops a command as Ctrl-C does (the default would end the process at once,
    # with no cleanup); only the main thread may set a handler
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _on_sigterm) if main_thread else None
    try:
        args = parser.parse_args(argv)
        return int(args._run(args))
    except SystemExit as e:  # argparse: --help, --version
        return int(e.code) if isinstance(e.code, int) else 2
    except KeyboardInterrupt as e:
        print("error: interrupted" + (" (SIGTERM)" * isinstance(e, _Terminated)), file=sys.stderr)
        return 143 if isinstance(e, _Terminated) else 130
    except CLIError as e:
        print(error_line(e), file=sys.stderr)
        return e.code
    except Exception as e:  # bad input, an unwritable file, a full disk, ...: never a traceback
        print(error_line(e), file=sys.stderr)
        return 2
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


if __name__ == "__main__":
    sys.exit(main())
