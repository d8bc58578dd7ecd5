"""Regenerate every published table, figure and JSON from the command the docs give for it.

    python examples/regenerate_tables.py --dry-run              # the commands, in order, and their cost
    python examples/regenerate_tables.py                        # everything (hours of CPU)
    python examples/regenerate_tables.py --only eval_grid,demo  # a subset, still in order
    make tables ONLY=eval_grid,demo                             # the same through the Makefile

The artifacts run in dependency order: the gain sweeps first (they write
``fvsa_env/models/tuned_gains.json``, which the engine embeds at build time, so the engine is
rebuilt with ``make build`` when the file changed), then the evaluations (which read the
tuned gains and the shipped policies in ``fvsa_env/models/``: the policies are evaluated, not
retrained), then the paper's figures, then the measurements of speed and accuracy. Each
command is the docs' own text (``python`` is this interpreter) and runs from the repository
root, so its files land where the docs cite them; where the docs cite a copy (``make demo``'s
``out/eval/`` as ``docs/eval_results.json`` and ``docs/figures/eval/``, ``make paper``'s
``out/paper/`` as ``docs/figures/paper/``) the files are copied there. The README and docs
tables that are rendered from a committed JSON are then rendered again into the Markdown
(``DOC_TABLES``; ``tests/test_docs_tables.py`` checks that the committed ones agree), so
``git diff`` afterwards shows what moved. Every command's output is also written to
``out/tables/<artifact>.log``.

Not everything can be regenerated this way, and ``--dry-run`` says which:

* an artifact whose inputs are not shipped (a checkpoint under ``runs/``) is skipped unless
  the file is there;
* the comparisons against an older engine need that build: ``--before DIR`` (the
  ``fvsa_env`` package of a checkout built with ``make build``);
* the tables of the measurements (``out/bench/*.json``) are written into the docs by hand;
* the learning curves are records of training runs (``NOT_REGENERATED``): retraining is not
  part of this.

``--smoke DIR`` runs the selected artifacts at their smallest sizes in a scratch directory
laid out like the repository (``DIR``; the docs, their JSON and the tuned gains copied
there), the copies and the table rendering included, without a rebuild: a check that the
commands and the steps around them still work, not a result.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GAINS = "fvsa_env/models/tuned_gains.json"

#: the presets of the first gain sweep and of the second (the other 19)
SWEEP1 = "pentagon/medium,pentagon/sparse,pentagon/dense,pentagon/gap,ring/medium"
#: the benchmark conditions but clean (each has its own gain sweep), and all of them
CONDITIONS_SWEPT = ("sensing-5m", "noisy", "disturbed", "saturated", "randomized", "realistic")
CONDITIONS_ALL = ("clean", *CONDITIONS_SWEPT)
#: the conditions grid's controllers
CONDITION_CONTROLLERS = "analytic,learned,ppo-dnu-pentagon,planner,replanner"
SWEEP2 = (
    "wedge/sparse,wedge/medium,wedge/dense,wedge/gap,line/sparse,line/medium,line/dense,"
    "line/gap,grid/sparse,grid/medium,grid/dense,grid/gap,ring/sparse,ring/dense,ring/gap,"
    "random/sparse,random/medium,random/dense,random/gap"
)

#: smallest sizes of each script (flag, value or None for a bare flag)
Flags = tuple[tuple[str, str | None], ...]
EVALUATE_SMOKE: Flags = (("--episodes", "2"), ("--num-envs", "2"), ("--no-progress", None))
THROUGHPUT_SMOKE: Flags = (
    ("--reps", "1"),
    ("--presets", "n5"),
    ("--skip", "numpy,scaling,roofline,vmas"),
    ("--quick", None),
)


@dataclass(frozen=True)
class Artifact:
    """One published artifact (or a group made by one command) and how to make it."""

    name: str
    stage: str  # "gains", "evaluation", "figures" or "measurement"
    commands: tuple[str, ...]  # as the docs write them
    outputs: tuple[str, ...]  # where the docs cite them (repository paths)
    cost_s: float | None  # wall seconds of all the commands on this 2-core machine
    cost_source: str  # where the estimate comes from
    deterministic: str  # does a rerun on an unchanged engine reproduce it?
    depends: tuple[str, ...] = ()  # what it reads that is made elsewhere
    requires: tuple[str, ...] = ()  # files that are not shipped: skipped without them
    copies: tuple[tuple[str, str], ...] = ()  # (from, to) after the commands
    tables: str = ""  # where its numbers appear in the docs
    before: bool = False  # needs --before (an older build): the path after --compare-with
    smoke: Flags = ()
    runnable: bool = True
    note: str = ""


ARTIFACTS: tuple[Artifact, ...] = (
    Artifact(
        "gains",
        "gains",
        (
            f"python examples/sweep_gain.py --episodes 100 --gains 0,1,2,5,10,15,20,30,50,100 "
            f"--presets {SWEEP1}",
        ),
        (GAINS, "docs/figures/gain_sweep.png"),
        720,
        "docs/results.md: about 12 min",
        "yes (the validation fields are seeded)",
        copies=(("out/sweep/gain_sweep.csv", "out/sweep/gain_sweep_first.csv"),),
        tables="docs/results.md: the first sweep's table (its g = 1 and g = 0 columns from "
        "out/sweep/gain_sweep_first.csv, by hand); the tuned gains table (rendered)",
        note="the second sweep writes out/sweep/gain_sweep.csv again, so this one's is kept "
        "as gain_sweep_first.csv",
        smoke=(
            ("--episodes", "2"),
            ("--gains", "5"),
            ("--alphas", "1"),
            ("--presets", "pentagon/medium"),
            ("--write", GAINS),
        ),
    ),
    Artifact(
        "gains_presets",
        "gains",
        (
            f"python examples/sweep_gain.py --episodes 100 --gains 2,5,10,15,30,50 --alphas 0.5,1,2 "
            f"--presets {SWEEP2} --figure docs/figures/gain_sweep_presets.png",
        ),
        (GAINS, "docs/figures/gain_sweep_presets.png"),
        480,
        "docs/results.md: about 8 min",
        "yes",
        tables="docs/results.md: the tuned gains table (rendered)",
        smoke=(
            ("--episodes", "2"),
            ("--gains", "5"),
            ("--alphas", "1"),
            ("--presets", "wedge/sparse"),
            ("--write", GAINS),
            ("--figure", "docs/figures/gain_sweep_presets.png"),
        ),
        note="its entries of tuned_gains.json record the command that wrote them, which was "
        "this one with --write, --figure and --out into runs/sweep: a rerun changes that text",
    ),
    Artifact(
        "gains_conditions",
        "gains",
        tuple(
            f"python examples/sweep_gain.py --condition {c} --episodes 100 "
            f"--gains 0,1,2,5,10,15,20,30,50,100 --presets {SWEEP1}"
            for c in CONDITIONS_SWEPT
        ),
        tuple(f"fvsa_env/models/tuned_gains_{c}.json" for c in CONDITIONS_SWEPT),
        3770,
        "the sweeps' printed seconds, 35 to 2 699 s each, while other runs shared the cores",
        "yes (the validation fields and the perturbations' seeds are seeded)",
        tables="docs/benchmark.md: the gains tuned under each condition (by hand)",
        smoke=(
            ("--episodes", "2"),
            ("--gains", "5"),
            ("--alphas", "1"),
            ("--presets", "pentagon/medium"),
        ),
        note="each writes its condition's file, and the curves to out/sweep/NAME/",
    ),
    Artifact(
        "demo",
        "evaluation",
        ("python -m fvsa_env evaluate --out out/eval --overwrite",),
        (
            "docs/eval_results.json",
            "docs/figures/eval/rates.png",
            "docs/figures/eval/clearance_hist.png",
            "docs/figures/eval/fields_grid.png",
        ),
        102,
        "README: 47 s of CPU, 1 min 42 s of wall clock (make demo)",
        "yes (results.json holds no timing); the seconds it prints, no",
        depends=(GAINS, "fvsa_env/models/student_waypoint.pt"),
        copies=(
            ("out/eval/results.json", "docs/eval_results.json"),
            ("out/eval/rates.png", "docs/figures/eval/rates.png"),
            ("out/eval/clearance_hist.png", "docs/figures/eval/clearance_hist.png"),
            ("out/eval/fields_grid.png", "docs/figures/eval/fields_grid.png"),
        ),
        tables="README: the default preset's table (rendered) and its prose; docs/results.md: "
        "the main result read, the paper's claims (pentagon column)",
        smoke=EVALUATE_SMOKE,
        note="make demo's run; the committed JSON still holds config.seconds and the student's "
        "old file name, which a rerun drops",
    ),
    Artifact(
        "eval_ring",
        "evaluation",
        (
            "python -m fvsa_env evaluate --controllers analytic,all-avoid,analytic-paper,no-avoid "
            "--formation ring --episodes 300 --json docs/eval_ring_results.json",
        ),
        ("docs/eval_ring_results.json",),
        30,
        "the JSON's config.seconds: 16 s of episodes, plus the imports",
        "yes (the committed JSON holds config.seconds, which a rerun drops)",
        depends=(GAINS,),
        tables="docs/results.md: the paper's claims (ring column), all-avoid on the ring",
        smoke=EVALUATE_SMOKE,
    ),
    Artifact(
        "eval_grid",
        "evaluation",
        (
            "python examples/evaluate_grid.py --episodes 300 --json docs/eval_grid.json "
            "--figure docs/figures/eval_grid.png --markdown",
        ),
        ("docs/eval_grid.json", "docs/figures/eval_grid.png"),
        2840,
        "the JSON's per-preset seconds: 1 558 s in all before the replanner (the planner 986 s "
        "of it, one thread), and the replanner's 1 283 s",
        "results yes; its seconds and config.command, no",
        depends=(
            GAINS,
            "fvsa_env/models/student_waypoint.pt",
            "fvsa_env/models/ppo_dnu_pentagon.zip",
        ),
        tables="README: the main result (rendered) and its bullets; docs/results.md: the "
        "ceiling and the interior robots; the specialist's 80.3 % (its pentagon/medium cell)",
        smoke=(
            ("--episodes", "2"),
            ("--presets", "pentagon/medium,ring/medium"),
            ("--threads", "1"),
        ),
        note="the committed file was run one controller at a time and merged with --from-json "
        "(the same results); its config.command and config.seconds are the first run's",
    ),
    Artifact(
        "eval_conditions",
        "evaluation",
        (
            f"python examples/evaluate_grid.py --presets {SWEEP1} --controllers "
            f"{CONDITION_CONTROLLERS} --conditions {','.join(CONDITIONS_ALL)} --episodes 300 "
            "--json docs/eval_conditions.json --figure docs/figures/eval_conditions.png "
            "--markdown",
        ),
        ("docs/eval_conditions.json", "docs/figures/eval_conditions.png"),
        4415,
        "the JSON's config.seconds (other runs shared the 2 cores)",
        "results yes; its seconds and config.command, no",
        depends=(
            *(f"fvsa_env/models/tuned_gains_{c}.json" for c in CONDITIONS_SWEPT),
            "fvsa_env/models/student_waypoint.pt",
            "fvsa_env/models/ppo_dnu_pentagon.zip",
        ),
        tables="README: Benchmark conditions, the grid (rendered); docs/benchmark.md: the "
        "tables per preset (rendered)",
        smoke=(
            ("--episodes", "2"),
            ("--presets", "pentagon/medium"),
            ("--controllers", "analytic,planner"),
            ("--conditions", "clean,noisy"),
            ("--threads", "1"),
        ),
    ),
    Artifact(
        "replanner",
        "evaluation",
        (
            "python -m fvsa_env evaluate --controllers analytic,replanner,planner,learned "
            "--formation pentagon --field dense --episodes 60",
        ),
        (),
        60,
        "estimated: the replanner's 0.4 s per episode (docs/benchmark.md) and the planner's "
        "pentagon/dense seconds in docs/eval_grid.json, for 60 fields",
        "yes",
        depends=(GAINS, "fvsa_env/models/student_waypoint.pt"),
        tables="docs/benchmark.md: the replanner's paragraph (prose, from the printed table)",
        smoke=EVALUATE_SMOKE,
    ),
    Artifact(
        "student_s1",
        "evaluation",
        (
            "python examples/evaluate_grid.py --controllers seed1=learned=runs/student-s1/best.pt "
            "--no-all-avoid --episodes 300 --json runs/grid/student-s1.json",
        ),
        (),
        165,
        "README: learned took 163 s with one thread over the grid",
        "yes",
        requires=("runs/student-s1/best.pt",),
        tables="README and docs/results.md: the second seed's 98.2 % (prose)",
        smoke=(("--episodes", "2"), ("--presets", "pentagon/medium"), ("--threads", "1")),
    ),
    Artifact(
        "ppo_s1",
        "evaluation",
        ("python -m fvsa_env evaluate --controllers learned=runs/ppo-central-s1/best.zip",),
        (),
        20,
        "the specialist's 4 s per 300 pentagon/medium fields in docs/eval_grid.json, plus "
        "the imports",
        "yes",
        requires=("runs/ppo-central-s1/best.zip",),
        tables="docs/results.md: the specialist's second seed, 81.0 % (prose and the runs table)",
        smoke=EVALUATE_SMOKE,
    ),
    Artifact(
        "generalist_eval",
        "evaluation",
        (),
        ("docs/generalist_eval.json",),
        None,
        "its per-preset seconds add to about 25 min (analytic, all-avoid and two checkpoints)",
        "yes, had it a command",
        requires=("runs/generalist-s0", "runs/generalist-s1"),
        tables="docs/results.md: the PPO generalist's table and prose",
        runnable=False,
        note="no command: the JSON records only its analytic part's command, and the PPO "
        "generalist's checkpoints (seed 0 at 3.1 M steps, seed 1 at 0.5 M) are not shipped",
    ),
    Artifact(
        "paper",
        "figures",
        ("python examples/reproduce_paper.py --out out/paper",),
        (
            "docs/figures/paper/fig2_recovery.png",
            "docs/figures/paper/fig3_one_obstacle.png",
            "docs/figures/paper/fig3_one_obstacle_g1.png",
            "docs/figures/paper/fig5_two_close_obstacles.png",
        ),
        10,
        "its docstring: a few seconds",
        "yes",
        copies=tuple(
            (f"out/paper/{f}", f"docs/figures/paper/{f}")
            for f in (
                "fig2_recovery.png",
                "fig3_one_obstacle.png",
                "fig3_one_obstacle_g1.png",
                "fig5_two_close_obstacles.png",
            )
        ),
        tables="docs/results.md: the paper's figures table (from the printed table and "
        "out/paper/metrics.json, by hand); README: Fig. 5 at g = 1",
    ),
    Artifact(
        "accuracy",
        "measurement",
        (
            "python benchmarks/accuracy.py --per-preset 5 --contacts 2 --method ark4,ark4/ars "
            "--json out/bench/accuracy.json",
        ),
        ("out/bench/accuracy.json",),
        900,
        "docs/engine.md: about 15 minutes",
        "yes (errors and substeps; not its seconds)",
        depends=(GAINS,),
        tables="docs/engine.md: Accuracy (both tables, the summary, the stability paragraph), "
        "by hand",
        smoke=(("--per-preset", "0"), ("--contacts", "0")),
    ),
    Artifact(
        "step_cost",
        "measurement",
        (
            "python benchmarks/step_cost.py --compare-with ../old/fvsa_env "
            "--json out/bench/step_cost.json",
        ),
        ("out/bench/step_cost.json",),
        150,
        "its docstring: ~1 min for one build; two builds alternate",
        "substeps yes; milliseconds no",
        depends=(GAINS,),
        tables="docs/engine.md: Cost, before and after, by hand",
        before=True,
        smoke=(("--fields", "1"), ("--presets", "pentagon/medium")),
    ),
    Artifact(
        "same_bits",
        "measurement",
        ("python benchmarks/step_cost.py --fields 10 --compare-with ../before/fvsa_env",),
        (),
        40,
        "a quarter of step_cost's fields",
        "the bit comparison yes; the speed-up no",
        before=True,
        tables="docs/performance.md: the same bits on 240 rollouts, 1.03-1.25x (prose)",
        smoke=(("--fields", "1"), ("--presets", "pentagon/medium")),
    ),
    Artifact(
        "throughput",
        "measurement",
        (
            "python benchmarks/throughput.py --reps 3 --num-envs 1024,4096 --threads 2 "
            "--stability-trials 0 --out out/bench/throughput.json",
        ),
        ("out/bench/throughput.json",),
        150,
        "docs/performance.md: 2.5 minutes",
        "no (timings)",
        tables="README: Performance; docs/performance.md: Targets, SIMD levels, the numpy "
        "baseline, the layers' costs; by hand (the before column needs the older build)",
        smoke=THROUGHPUT_SMOKE,
    ),
    Artifact(
        "throughput_scaling",
        "measurement",
        (
            "python benchmarks/throughput.py --reps 3 --skip env,numpy,vmas,roofline "
            "--out out/bench/scaling_after.json",
        ),
        ("out/bench/scaling_after.json",),
        150,
        "estimated: at most the first command's 2.5 min, whose sections it repeats",
        "no (timings)",
        tables="docs/performance.md: Pair searches linear in n, by hand",
        smoke=THROUGHPUT_SMOKE,
    ),
    Artifact(
        "throughput_overhead",
        "measurement",
        (
            "python benchmarks/throughput.py --reps 5 --presets ring10 --num-envs 64 --threads 1 "
            "--skip numpy,vmas,scaling,roofline --out out/bench/overhead.json",
        ),
        ("out/bench/overhead.json",),
        150,
        "estimated: at most the first command's 2.5 min, whose sections it repeats",
        "no (timings)",
        tables="docs/performance.md: the layers' costs, by hand",
        smoke=THROUGHPUT_SMOKE,
    ),
    Artifact(
        "roofline",
        "measurement",
        (
            "python benchmarks/throughput.py --reps 3 --skip env,numpy,vmas,scaling "
            "--out out/bench/roofline.json",
        ),
        ("out/bench/roofline.json",),
        150,
        "estimated: at most the first command's 2.5 min, whose sections it repeats",
        "flops yes; nanoseconds no",
        tables="docs/performance.md: Roofline, by hand",
        smoke=THROUGHPUT_SMOKE,
    ),
    Artifact(
        "render",
        "measurement",
        ("python benchmarks/render.py",),
        (),
        90,
        "its docstring: ~1.5 min",
        "no (timings)",
        tables="docs/benchmark.md: Rendering, by hand",
        smoke=(("--frames", "1"), ("--repeats", "1"), ("--steps", "5"), ("--walls", "100")),
    ),
    Artifact(
        "serve",
        "measurement",
        ("python benchmarks/serve.py --out out/bench/serve.json",),
        ("out/bench/serve.json",),
        240,
        "its docstring: ~4 min",
        "no (timings)",
        tables="README: The environment server; docs/serve.md: Speed; by hand",
        smoke=(("--quick", None),),
    ),
    Artifact(
        "rllib_envs",
        "measurement",
        ("python benchmarks/rllib_envs.py --steps 3000 --envs 8 --repeats 5",),
        (),
        150,
        "estimated from docs/ray.md's rates: 6 contenders x 5 repeats of 3000 steps",
        "no (timings)",
        tables="docs/ray.md: the envs table, by hand",
        smoke=(("--steps", "100"), ("--envs", "2"), ("--repeats", "1")),
    ),
    Artifact(
        "rllib_train",
        "measurement",
        (
            "python examples/train_rllib.py --num-env-runners 2 --iterations 3 --out runs/rllib-r2",
            "python examples/train_rllib.py --num-env-runners 1 --iterations 3 --out runs/rllib-r1",
        ),
        (),
        180,
        "estimated from docs/ray.md's rates: 3 iterations of 4000 env steps each",
        "no (timings; the validation success depends on RLlib's random start)",
        tables="docs/ray.md: the sampling table, by hand",
        note="the second command is the first with one runner (the docs say '(and "
        "--num-env-runners 1)'); its --out is this script's choice",
    ),
    Artifact(
        "ray_evaluate",
        "measurement",
        (
            "python benchmarks/ray_evaluate.py --episodes 300 --repeats 2",
            "python benchmarks/ray_evaluate.py --episodes 1280 --repeats 1 --skip-cli-default",
        ),
        (),
        250,
        "docs/ray.md's table: the contenders' seconds added up",
        "the records yes; the timings no",
        depends=(GAINS, "fvsa_env/models/student_waypoint.pt"),
        tables="docs/ray.md: the evaluation speed table, by hand",
        note="the docs give the second command as its flags ('the same with ...')",
        smoke=(
            ("--episodes", "2"),
            ("--num-envs", "2"),
            ("--repeats", "1"),
            ("--controllers", "analytic"),
            ("--skip-cli-default", None),
        ),
    ),
    Artifact(
        "soak",
        "measurement",
        (
            "python benchmarks/soak.py --out out/bench/soak.json",
            "python benchmarks/soak.py --pickle-every 20000 --out out/bench/soak_pickle.json",
        ),
        ("out/bench/soak.json", "out/bench/soak_pickle.json"),
        1210,
        "docs/robustness.md: 10^7 steps at 16 539 steps/s, each",
        "the counts yes; RSS and speed no",
        tables="docs/robustness.md: the soak test, by hand",
        smoke=(
            ("--steps", "2000"),
            ("--num-envs", "4"),
            ("--reset-every", "100"),
            ("--rss-tolerance-mb", "1000"),
        ),
        note="the docs give the --pickle-every run as a flag only; its --out is this "
        "script's choice",
    ),
)

#: published figures that record a training run, and the command that made each: not
#: regenerated here (the policies are evaluated, not retrained)
NOT_REGENERATED = {
    "docs/figures/training_curve.png": "python examples/train_residual.py --algo ppo --mode "
    "central --timesteps 3000000 --seed 0 --no-progress --out runs/final-ppo-central-s0 --ship",
    "docs/figures/generalist_curve.png": "python examples/distill_planner.py --iterations 8 "
    "--episodes 16 --batch-size 512 --seed 0 --out runs/student-s0",
    "docs/figures/generalist_realistic_curve.png": "python examples/distill_planner.py --init "
    "fvsa_env/models/student_waypoint.pt --baseline fvsa_env/models/student_waypoint.pt "
    "--conditions clean,realistic --iterations 3 --episodes 16 --batch-size 512 --seed 0 "
    "--out runs/student-realistic-s0",
    "docs/figures/generalist_ppo_curve.png": "python examples/train_generalist.py --timesteps "
    "30000000 --max-seconds 3500 --seed 0 --out runs/generalist-s0 --resume",
}

STAGES = ("gains", "evaluation", "figures", "measurement")


# -- README and docs tables rendered from a committed JSON ---------------------------------


def _load_example(name: str):
    """A module of examples/ (this script's directory), by file name."""
    import importlib.util

    path = Path(__file__).resolve().parent / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_fvsa_example_{name}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def render_grid(report: dict) -> str:
    """The README's main table: ``evaluate_grid.py --markdown`` of docs/eval_grid.json."""
    return _load_example("evaluate_grid").markdown(report)


def render_demo(report: dict) -> str:
    """The README's default-preset table: evaluate's terminal table of
    docs/eval_results.json, without its first line (the run's fields and seeds)."""
    from fvsa_env.benchmark.report import format_report

    return format_report(report).split("\n", 2)[2]


def render_tuned_gains(table: dict) -> str:
    """docs/results.md's table of the tuned g, alpha = b and their validation success."""
    formations = ("pentagon", "wedge", "line", "grid", "ring", "random")
    fields = ("sparse", "medium", "dense", "gap")
    lines = ["| formation | " + " | ".join(fields) + " |", "|---" * (1 + len(fields)) + "|"]
    for f in formations:
        cells = []
        for fl in fields:
            e = table.get(f"{f}/{fl}")
            cells.append(
                "—"
                if e is None
                else f"{e['nu_gain']:g}, {e['alpha']:g} ({100 * e['validation_success_rate']:.0f} %)"
            )
        lines.append(f"| {f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: the rows of docs/results.md's table of the PPO generalist, by controller
GENERALIST_ROWS = {
    "analytic": "tuned analytic",
    "generalist-s0": "generalist, seed 0, 3.1 M steps (last checkpoint)",
    "generalist-s1": "generalist, seed 1, 0.5 M steps (last checkpoint)",
}


def render_generalist(report: dict) -> str:
    """docs/results.md's table of the PPO generalist: mean success per field over the six
    formations, and over all 24 presets, from docs/generalist_eval.json."""
    fields = ("sparse", "medium", "dense", "gap")
    lines = ["| | " + " | ".join(fields) + " | all 24 |", "|---" * (2 + len(fields)) + "|"]
    presets = report["presets"]
    for name, label in GENERALIST_ROWS.items():
        groups = [[e for p, e in presets.items() if p.endswith(f"/{fl}")] for fl in fields]
        groups.append(list(presets.values()))
        cells = [
            f"{100 * sum(e['controllers'][name]['success_rate'] for e in g) / len(g):.1f} %"
            for g in groups
        ]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_conditions(report: dict) -> str:
    """The README's conditions grid: ``evaluate_grid.py --conditions ... --markdown``'s
    summary table of docs/eval_conditions.json."""
    return _load_example("evaluate_grid").conditions_summary(report)


def render_conditions_success(report: dict) -> str:
    """docs/benchmark.md's per-preset success under each condition."""
    return _load_example("evaluate_grid").conditions_table(report)


def render_conditions_rates(report: dict) -> str:
    """docs/benchmark.md's per-preset safe / reached rates under each condition."""
    return _load_example("evaluate_grid").conditions_table(report, rates=True)


@dataclass(frozen=True)
class DocTable:
    """A table of a doc rendered from a JSON: found in the doc by its first line."""

    doc: str
    source: str
    render: Callable[[dict], str]


DOC_TABLES: tuple[DocTable, ...] = (
    DocTable("README.md", "docs/eval_grid.json", render_grid),
    DocTable("README.md", "docs/eval_results.json", render_demo),
    DocTable("docs/results.md", GAINS, render_tuned_gains),
    DocTable("docs/results.md", "docs/generalist_eval.json", render_generalist),
    DocTable("README.md", "docs/eval_conditions.json", render_conditions),
    DocTable("docs/benchmark.md", "docs/eval_conditions.json", render_conditions_success),
    DocTable("docs/benchmark.md", "docs/eval_conditions.json", render_conditions_rates),
)


def find_table(text: str, first_line: str) -> tuple[int, int]:
    """The line range [start, end) of the table whose first line is ``first_line``: a
    Markdown table runs while its lines start with ``|``, a table in a fenced block up to
    the fence."""
    lines = text.split("\n")
    starts = [i for i, line in enumerate(lines) if line == first_line]
    if not starts:
        # a table whose columns changed: the one that begins with the same first two
        # column names (so a stale table is found, and rewritten or reported as stale)
        head = first_line.split()[:2] if not first_line.startswith("|") else None
        starts = [i for i, line in enumerate(lines) if head and line.split()[:2] == head]
    if len(starts) != 1:
        raise LookupError(f"{len(starts)} tables begin with {first_line!r}")
    start = end = starts[0]
    if first_line.startswith("|"):
        while end < len(lines) and lines[end].startswith("|"):
            end += 1
    else:
        while end < len(lines) and not lines[end].startswith("```"):
            end += 1
    return start, end


def doc_table_text(root: Path, t: DocTable) -> tuple[str, str]:
    """(the table as the doc has it, the table rendered from its JSON)."""
    rendered = t.render(json.loads((root / t.source).read_text(encoding="utf-8")))
    text = (root / t.doc).read_text(encoding="utf-8")
    start, end = find_table(text, rendered.split("\n", 1)[0])
    return "\n".join(text.split("\n")[start:end]), rendered


def rewrite_doc_table(root: Path, t: DocTable) -> bool:
    """Render ``t`` from its JSON into its doc; True if the doc changed."""
    rendered = t.render(json.loads((root / t.source).read_text(encoding="utf-8")))
    path = root / t.doc
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    start, end = find_table(text, rendered.split("\n", 1)[0])
    new = "\n".join([*lines[:start], rendered, *lines[end:]])
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text


# -- running --------------------------------------------------------------------------------


def _with(argv: list[str], flags: Flags) -> list[str]:
    """``argv`` with each flag's value replaced, or the flag appended."""
    argv = list(argv)
    for flag, value in flags:
        if flag in argv:
            if value is not None:
                argv[argv.index(flag) + 1] = value
        else:
            argv += [flag] if value is None else [flag, value]
    return argv


def argv_of(a: Artifact, command: str, before: str | None, smoke: bool) -> list[str]:
    """The command as run: this interpreter for ``python``, the older build for
    ``--compare-with``, the smallest sizes with ``smoke``."""
    argv = shlex.split(command)
    if a.before:
        if before is None:
            raise ValueError(f"{a.name}: needs --before DIR (an older build)")
        argv = _with(argv, (("--compare-with", before),))
    if smoke:
        argv = _with(argv, a.smoke)
    assert argv[0] == "python", command
    return [sys.executable, *argv[1:]]


def _fmt_cost(s: float | None) -> str:
    if s is None:
        return "?"
    if s < 90:
        return f"{s:.0f} s"
    return f"{s / 60:.1f} min" if s < 600 else f"{s / 60:.0f} min"


def why_not(a: Artifact, root: Path, before: str | None, smoke: bool) -> str | None:
    """Why ``a`` cannot run now (None: it can)."""
    if not a.runnable:
        return a.note
    if a.before and before is None:
        return "needs an older build: --before DIR (make tables BEFORE=DIR)"
    missing = [p for p in a.requires if not (root / p).exists()]
    if missing and not smoke:
        return f"needs {', '.join(missing)} (not shipped: made by training)"
    if smoke and a.requires:
        return "needs an unshipped checkpoint (no smoke run)"
    return None


def select(only: str | None) -> list[Artifact]:
    names = [a.name for a in ARTIFACTS]
    if not only:
        return list(ARTIFACTS)
    wanted = [n.strip() for n in only.split(",") if n.strip()]
    unknown = [n for n in wanted if n not in names]
    if unknown:
        raise SystemExit(
            f"error: --only: unknown artifact {', '.join(unknown)} (known: {', '.join(names)})"
        )
    return [a for a in ARTIFACTS if a.name in wanted]


def dry_run(chosen: list[Artifact], before: str | None) -> None:
    total = 0.0
    unknown = 0
    for stage in STAGES:
        group = [a for a in chosen if a.stage == stage]
        if not group:
            continue
        print(f"== {stage}")
        for a in group:
            reason = why_not(a, ROOT, before, smoke=False)
            status = "" if reason is None else f"   [skipped: {reason}]"
            print(
                f"{a.name}: ~{_fmt_cost(a.cost_s)} ({a.cost_source}); deterministic: "
                f"{a.deterministic}{status}"
            )
            for c in a.commands:
                shown = c
                if a.before and before is not None:
                    shown = shlex.join(_with(shlex.split(c), (("--compare-with", before),)))
                print(f"    {shown}")
            for src, dst in a.copies:
                print(f"    cp {src} {dst}")
            if a.outputs:
                print(f"    writes: {', '.join(a.outputs)}")
            if a.depends:
                print(f"    reads: {', '.join(a.depends)}")
            if a.tables:
                print(f"    in the docs: {a.tables}")
            if a.note and a.runnable:
                print(f"    note: {a.note}")
            if reason is None:
                if a.cost_s is None:
                    unknown += 1
                else:
                    total += a.cost_s
        if stage == "gains":
            print(f"  (then `make build` if {GAINS} changed: the engine embeds it)")
    tables = [t for t in DOC_TABLES if any(t.source in a.outputs for a in chosen)]
    if tables:
        print("== rendered into the docs afterwards")
        for t in tables:
            print(f"    {t.doc}: the table from {t.source}")
    print(f"== not regenerated (training records): {', '.join(NOT_REGENERATED)}")
    more = f" and {unknown} of unrecorded cost" if unknown else ""
    print(f"total: ~{total / 3600:.1f} h of wall clock on this machine{more}")


def _smoke_root(work: Path) -> None:
    """A scratch directory laid out like the repository: the scripts linked, the docs,
    their JSON and the tuned gains copied (they are written)."""
    work.mkdir(parents=True, exist_ok=True)
    for d in ("examples", "benchmarks"):
        if not (work / d).exists():
            (work / d).symlink_to(ROOT / d)
    for p in [ROOT / "README.md", *ROOT.glob("docs/*.md"), *ROOT.glob("docs/*.json"), ROOT / GAINS]:
        dst = work / p.relative_to(ROOT)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(p, dst)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else ""


def _run(argv: list[str], cwd: Path, log: Path) -> int:
    print("$ " + shlex.join(["python", *argv[1:]]), flush=True)
    with open(log, "a", encoding="utf-8") as f:
        f.write("$ " + shlex.join(argv) + "\n")
        f.flush()
        proc = subprocess.Popen(
            argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        assert proc.stdout is not None
        for line in proc.stdout:
            sys.stdout.write(line)
            f.write(line)
        return proc.wait()


def _rebuild(smoke: bool) -> bool:
    """``make build`` after the tuned gains changed (the engine embeds them); False if it
    failed."""
    if smoke:
        print(f"== {GAINS} changed (smoke: no rebuild)", flush=True)
        return True
    print(f"== {GAINS} changed: make build (the engine embeds it)", flush=True)
    if subprocess.run([os.environ.get("MAKE", "make"), "build"], cwd=ROOT).returncode != 0:
        print("error: make build failed", file=sys.stderr)
        return False
    return True


def run(chosen: list[Artifact], before: str | None, smoke_dir: Path | None) -> int:
    root = ROOT if smoke_dir is None else smoke_dir.resolve()
    if smoke_dir is not None:
        _smoke_root(root)
    logs = root / "out" / "tables"
    logs.mkdir(parents=True, exist_ok=True)
    gains_before = _digest(root / GAINS)
    made: list[Artifact] = []
    failed: list[str] = []
    rebuilt = False
    for a in chosen:
        if a.stage != "gains" and not rebuilt and _digest(root / GAINS) != gains_before:
            rebuilt = True
            if not _rebuild(smoke_dir is not None):
                return 1
        reason = why_not(a, root, before, smoke_dir is not None)
        if reason is not None:
            print(f"== {a.name}: skipped: {reason}", flush=True)
            continue
        print(f"== {a.name} (~{_fmt_cost(a.cost_s)})", flush=True)
        log = logs / f"{a.name}.log"
        log.write_text("", encoding="utf-8")
        t0 = time.perf_counter()
        ok = True
        for c in a.commands:
            if _run(argv_of(a, c, before, smoke_dir is not None), root, log) != 0:
                ok = False
                break
        if ok:
            for src, dst in a.copies:
                (root / dst).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(root / src, root / dst)
                print(f"cp {src} {dst}")
            made.append(a)
        else:
            failed.append(a.name)
        print(f"== {a.name}: {'done' if ok else 'FAILED'} in {time.perf_counter() - t0:.0f} s")
    if (
        not rebuilt
        and _digest(root / GAINS) != gains_before
        and not _rebuild(smoke_dir is not None)
    ):
        return 1
    for t in DOC_TABLES:
        if any(t.source in a.outputs for a in made):
            changed = rewrite_doc_table(root, t)
            print(f"{t.doc}: the table from {t.source} {'rewritten' if changed else 'unchanged'}")
    if failed:
        print(f"error: failed: {', '.join(failed)} (logs in {logs})", file=sys.stderr)
        return 1
    print(
        f"logs in {logs}; `git diff` shows what moved"
        if smoke_dir is None
        else f"smoke run in {root}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--only", default=None, help="comma list of artifacts (default: all)")
    ap.add_argument("--dry-run", action="store_true", help="list the commands and their cost")
    ap.add_argument(
        "--before",
        default=None,
        metavar="DIR",
        help="the fvsa_env package of an older build, for the comparisons (--compare-with)",
    )
    ap.add_argument(
        "--smoke",
        type=Path,
        default=None,
        metavar="DIR",
        help="run at the smallest sizes in the scratch directory DIR (no rebuild)",
    )
    args = ap.parse_args(argv)
    chosen = select(args.only)
    if args.dry_run:
        dry_run(chosen, args.before)
        return 0
    return run(chosen, args.before, args.smoke)


if __name__ == "__main__":
    raise SystemExit(main())
