"""Every example in the README and the docs runs as written.

The test reads README.md and docs/*.md: every fenced Python block, every command in a fenced shell block
and every inline command that starts with ``python``. Each runs from a scratch directory
laid out like the repository (``examples/`` and ``benchmarks/`` linked in), in this
process, with its *size* scaled down (fewer episodes, timesteps, gains; quick benchmark
modes) and the few writes that would land inside the package (``--write`` of the gain
sweep) redirected into the scratch directory, and ``--ship`` of training left out (it
copies into the checkout's ``fvsa_env/models``). Everything else —
the program, its options, relative paths, the controllers — is the README's text.

A command this file does not know fails the test: add its scaling below.
"""

from __future__ import annotations

import re
import runpy
import shlex
import shutil
import sys
from pathlib import Path

import pytest
import tomllib

from tests.helpers.common import ROOT

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
README = "\n".join(p.read_text(encoding="utf-8") for p in DOCS)


def _fenced(text: str) -> list[tuple[str, str]]:
    return re.findall(r"^```(\w*)\n(.*?)^```", text, re.S | re.M)


def python_blocks() -> list[str]:
    return [body for lang, body in _fenced(README) if lang == "python"]


def commands() -> list[str]:
    out: list[str] = []
    for _lang, body in _fenced(README):
        for line in body.splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if re.match(r"(python|fvsa-env|make|pip|maturin)\s", line):
                out.append(line)
    # (fenced blocks indented in a list item too: their fences would pair the backticks
    # after them the wrong way round)
    prose = re.sub(r"^[ \t]*```.*?^[ \t]*```", "", README, flags=re.S | re.M)
    for m in re.finditer(r"`([^`]+)`", prose):
        text = " ".join(m.group(1).split())
        argv = text.split()
        if argv[0] == "python" and (argv[1:2] != ["-m"] or len(argv) > 3):
            out.append(text)  # (not a bare mention such as `python -m fvsa_env`)
    return list(dict.fromkeys(out))


def _set(args: list[str], flag: str, value: str) -> list[str]:
    """``args`` with ``flag value`` replaced (or appended)."""
    args = list(args)
    if flag in args:
        args[args.index(flag) + 1] = value
    else:
        args += [flag, value]
    return args


def _scale_evaluate(args: list[str]) -> list[str]:
    args = _set(args, "--episodes", "2")
    args = _set(args, "--num-envs", "2")
    return [*args, "--no-progress"]


def _scale(script: str, args: list[str], work: Path) -> list[str]:
    if script == "examples/sweep_gain.py":
        gains = args[args.index("--gains") + 1].split(",")[:2] if "--gains" in args else ["5"]
        args = _set(args, "--episodes", "2")
        args = _set(args, "--gains", ",".join(gains))
        args = _set(args, "--alphas", "1")
        return _set(args, "--write", str(work / "tuned_gains.json"))
    if script == "examples/train_residual.py":
        args = [a for a in args if a != "--ship"]  # it would write into the package's models
        for flag, v in (("--timesteps", "256"), ("--num-envs", "2"), ("--eval-every", "256")):
            args = _set(args, flag, v)
        return _set(args, "--val-episodes", "2")
    if script == "examples/reproduce_paper.py":
        return args
    if script == "benchmarks/soak.py":
        for flag, v in (("--steps", "2000"), ("--num-envs", "4"), ("--reset-every", "100")):
            args = _set(args, flag, v)
        args = _set(args, "--pickle-every", "200")
        return _set(args, "--rss-tolerance-mb", "1000")  # a short run has no warm-up to speak of
    if script == "benchmarks/accuracy.py":
        # one paper case: a saturated episode costs Radau minutes (tests/test_accuracy.py
        # judges the saturated cases)
        return _set(_set(args, "--per-preset", "0"), "--cases", "fig3_one_obstacle")
    if "--compare-with" in args:
        # the "older build": a copy of this one (a copy, so its extension is a separate
        # file that loads under the other package name)
        other = (work / args[args.index("--compare-with") + 1]).resolve()
        if not other.exists():
            import fvsa_env

            src = Path(fvsa_env.__file__).parent
            shutil.copytree(src, other, ignore=shutil.ignore_patterns("__pycache__"))
    if script == "benchmarks/step_cost.py":
        args = _set(args, "--fields", "1")
        return _set(args, "--presets", "pentagon/medium")
    if script == "benchmarks/throughput.py":
        skipped = args[args.index("--skip") + 1].split(",") if "--skip" in args else []
        args = [a for a in args if a != "--quick"]
        args = _set(args, "--reps", "1")
        args = _set(args, "--presets", "n5")
        skip = "numpy,scaling,roofline,vmas" + (",env" if "env" in skipped else "")
        if "--episodes" in args or "--compare-with" in args:
            # whole episodes of a few small envs, each case a process, one repeat
            for flag, v in (("--episode-num-envs", "4"), ("--episode-steps", "40"),
                            ("--episode-reps", "1")):  # fmt: skip
                args = _set(args, flag, v)
        return [*_set(args, "--skip", skip), "--quick"]
    if script == "examples/train_rllib.py":
        for flag, v in (("--iterations", "1"), ("--train-batch", "100"), ("--minibatch", "50"),
                        ("--epochs", "1"), ("--envs-per-runner", "1"), ("--hidden", "8"),
                        ("--max-episode-steps", "50"), ("--val-episodes", "2"),
                        ("--sampling-steps", "50")):  # fmt: skip
            args = _set(args, flag, v)
        return _set(args, "--num-env-runners", "1")
    if script == "benchmarks/rllib_envs.py":
        for flag, v in (("--steps", "100"), ("--envs", "2"), ("--repeats", "1")):
            args = _set(args, flag, v)
        return args
    if script == "benchmarks/ray_evaluate.py":
        for flag, v in (("--episodes", "2"), ("--num-envs", "2"), ("--repeats", "1")):
            args = _set(args, flag, v)
        return [*_set(args, "--controllers", "analytic"), "--skip-cli-default"]
    if script == "examples/evaluate_grid.py":
        args = _set(args, "--episodes", "2")
        args = _set(args, "--presets", "pentagon/medium,ring/medium")
        if "--conditions" in args:  # the first and the last (every condition at once)
            args = _set(args, "--presets", "pentagon/medium")
            named = args[args.index("--conditions") + 1].split(",")
            args = _set(args, "--conditions", ",".join(dict.fromkeys([named[0], named[-1]])))
        return _set(args, "--threads", "1")
    if script == "examples/train_generalist.py":
        args = [a for a in args if a not in ("--ship", "--resume")]
        for flag, v in (("--timesteps", "256"), ("--n-steps", "8"), ("--envs-per-preset", "1"),
                        ("--eval-every", "100000"), ("--val-episodes", "1"),
                        ("--val-presets", "pentagon/medium,random/gap")):  # fmt: skip
            args = _set(args, flag, v)
        return _set(args, "--out", str(work / "runs" / "generalist"))
    if script == "examples/distill_planner.py":
        args = [a for a in args if a != "--ship"]
        for flag, v in (("--iterations", "0"), ("--episodes", "1"), ("--updates", "5"),
                        ("--val-episodes", "1"),
                        ("--val-presets", "pentagon/medium,random/gap")):  # fmt: skip
            args = _set(args, flag, v)
        for flag in ("--init", "--baseline"):  # the shipped student, read from the checkout
            if flag in args:
                args = _set(args, flag, str(ROOT / args[args.index(flag) + 1]))
        return args
    if script == "benchmarks/serve.py":
        return [*args, "--quick"]
    if script == "benchmarks/render.py":
        for flag, v in (("--frames", "1"), ("--repeats", "1"), ("--steps", "5")):
            args = _set(args, flag, v)
        return _set(args, "--walls", "100")  # Pillow takes a minute a frame for a 3e4 m one
    if script == "examples/regenerate_tables.py":
        if "--dry-run" in args:
            return args
        # its smoke mode runs the artifacts at their smallest sizes in a scratch copy
        assert "--smoke" in args, "a full regeneration takes hours"
        return _set(args, "--smoke", str(work / "tables-smoke"))
    raise AssertionError(f"README runs {script}: add its scaling to tests/test_readme.py")


@pytest.fixture(scope="module", autouse=True)
def package_models_untouched():
    """No README command writes into the checkout's shipped models or figures."""
    import hashlib

    def digests() -> dict[str, str]:
        files = [*(ROOT / "fvsa_env" / "models").iterdir(), *(ROOT / "docs" / "figures").rglob("*")]
        return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in files if p.is_file()}

    before = digests()
    yield
    assert digests() == before


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """A scratch directory laid out like the repository root."""
    w = tmp_path_factory.mktemp("readme")
    (w / "examples").mkdir()
    for p in (ROOT / "examples").iterdir():
        (w / "examples" / p.name).symlink_to(p)
    (w / "benchmarks").symlink_to(ROOT / "benchmarks")
    (w / "fvsa_env" / "models").mkdir(parents=True)
    return w


def _run(cmd: str, work: Path, monkeypatch) -> None:
    from fvsa_env.__main__ import main

    argv = shlex.split(cmd)
    monkeypatch.chdir(work)
    monkeypatch.syspath_prepend(str(work))  # what `python -m` does with the current directory
    if argv[0] == "fvsa-env" or argv[:3] == ["python", "-m", "fvsa_env"]:
        rest = argv[1:] if argv[0] == "fvsa-env" else argv[3:]
        if rest and rest[0] == "evaluate":
            rest = _scale_evaluate(rest)
        assert main(rest) == 0, cmd
        return
    assert argv[0] == "python" and argv[1].endswith(".py"), cmd
    script, args = argv[1], _scale(argv[1], argv[2:], work)
    # two documented commands that differ only in what scaling sets (their sizes, Ray's
    # runner count) or in where they write are one run at the test's size
    key = (script, *_without_outputs(args))
    if key in _SCALED_RUNS:
        print(f"{cmd}: at the test's size the same run as {_SCALED_RUNS[key]}")
        return
    _SCALED_RUNS[key] = cmd
    monkeypatch.setattr(sys, "argv", [script, *args])
    try:
        runpy.run_path(str(work / script), run_name="__main__")
    except SystemExit as e:
        assert e.code in (0, None), (cmd, e.code)


#: The scaled script runs done so far (script and arguments without their outputs) and the
#: documented command of each.
_SCALED_RUNS: dict[tuple[str, ...], str] = {}


def _without_outputs(args: list[str]) -> list[str]:
    out, skip = [], False
    for a in args:
        if skip:
            skip = False
        elif a in ("--out", "--json"):
            skip = True
        else:
            out.append(a)
    return out


def _make_targets() -> set[str]:
    text = (ROOT / "Makefile").read_text()
    return set(re.findall(r"^([\w-]+):", text, re.M))


def _extras() -> set[str]:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return set(meta["project"]["optional-dependencies"])


def test_makefile_phony_names_only_real_targets_and_ci_runs_lint():
    text = (ROOT / "Makefile").read_text()
    (phony,) = re.findall(r"^\.PHONY:(.*)$", text, re.M)
    assert set(phony.split()) <= _make_targets(), set(phony.split()) - _make_targets()
    ci = (ROOT / ".ci" / "run").read_text()
    assert re.search(r"^make lint$", ci, re.M) and re.search(r"^make test$", ci, re.M)


def test_benchmark_doc_lists_every_evaluate_option():
    from fvsa_env.__main__ import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    evaluate = sub.choices["evaluate"]  # type: ignore[attr-defined]
    options = [o for a in evaluate._actions for o in a.option_strings if o.startswith("--")]
    doc = (ROOT / "docs" / "benchmark.md").read_text(encoding="utf-8")
    missing = [o for o in options if o != "--help" and f"`{o}" not in doc]
    assert len(options) > 10 and missing == []
    # the options table has one row per option of --help, no more, no fewer
    rows = re.findall(r"^\| `(--[\w-]+)[^`]*` \|", doc, re.M)
    assert sorted(rows) == sorted(o for o in options if o != "--help")
    # and the controllers table one row per controller name of --help's list
    from fvsa_env.controllers import CONTROLLERS, DEPRECATED

    section = doc.split("## Controllers", 1)[1]
    names = re.findall(r"^\| `([^`]+)` \|", section, re.M)
    assert names == list(CONTROLLERS)
    for old in DEPRECATED:
        assert f"`{old}`" in section, old


def test_readme_has_examples():
    assert len(python_blocks()) >= 2
    assert len(commands()) >= 10


@pytest.mark.parametrize("block", range(len(python_blocks())))
def test_python_block_runs(block, work, monkeypatch):
    monkeypatch.chdir(work)
    code = python_blocks()[block]
    exec(compile(code, f"README.md python block {block}", "exec"), {"__name__": "__readme__"})


# Commands another test already runs in full: the wheel (tests/test_wheel.py builds it,
# installs it with pip and runs the console script from another directory).
COVERED = {
    "maturin build --release": "tests/test_wheel.py",
    'pip install "$(ls target/wheels/fvsa_env-*.whl)[rl]"': "tests/test_wheel.py",
    "python examples/benchmarl_task.py --frames 6000 --algorithm mappo": (
        "tests/test_toolchains.py::test_benchmarl_task_example_trains"
    ),
    # servers that run until a signal: started, used and stopped by SIGINT/SIGTERM there
    "fvsa-env serve --port 50051": "tests/test_serve.py::test_the_cli_server_stops_cleanly_on_a_signal",
    "fvsa-env serve": "tests/test_serve.py::test_the_cli_server_stops_cleanly_on_a_signal",
    "fvsa-env serve --port 0": "tests/test_serve.py::test_the_cli_server_stops_cleanly_on_a_signal",
    # (its options on the loopback address there: tests bind nothing else)
    'fvsa-env serve --host 0.0.0.0 --token "$TOKEN" --tls-cert cert.pem --tls-key key.pem': (
        "tests/test_serve.py::test_tls_with_a_token"
    ),
}

# Checkpoints that README commands evaluate, and the README text that makes each: the
# second training seed (the training command with --seed 1 and that output folder), and
# the checkpoint the SB3 example block saves.
NEEDS = {
    "runs/ppo-central-s1/best.zip": "python examples/train_residual.py --algo ppo --mode central"
    " --timesteps 3000000 --seed 1 --no-progress --out runs/ppo-central-s1",
    "runs/mine/model.zip": "save_checkpoint(model, ",
    "runs/student-s1/best.pt": "python examples/distill_planner.py --iterations 8 --episodes 16"
    " --batch-size 512 --seed 1 --out runs/student-s1",
}


#: Commands of the slow tier: they start Ray, train, time a benchmark section, or run
#: several of these (the regeneration's smoke mode).
SLOW = re.compile(
    r"--ray|ray_|rllib|train_|distill_|benchmarks/|evaluate_grid|reproduce_paper|--smoke"
)


@pytest.mark.parametrize(
    "cmd", [pytest.param(c, marks=pytest.mark.slow) if SLOW.search(c) else c for c in commands()]
)
def test_command_runs(cmd, work, monkeypatch):
    argv = shlex.split(cmd)
    if argv[0] == "make":
        assert argv[1] in _make_targets(), f"{cmd}: no such Makefile target"
        return
    if cmd in COVERED:
        return
    if argv[0] == "pip":
        m = re.search(r"\.\[([\w,]+)\]", cmd)
        assert m and set(m.group(1).split(",")) <= _extras(), cmd
        return
    assert argv[0] in ("python", "fvsa-env"), f"{cmd}: unknown program"
    for path, maker in NEEDS.items():
        if path in cmd and not (work / path).exists():
            blocks = [b for b in python_blocks() if maker in b]
            if blocks:
                monkeypatch.chdir(work)
                exec(compile(blocks[0], "README.md", "exec"), {"__name__": "__readme__"})
            else:
                _run(maker, work, monkeypatch)
    _run(cmd, work, monkeypatch)
