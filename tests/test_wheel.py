"""The wheel: ``maturin build --release`` gives an abi3 wheel that installs into a fresh venv
without a Rust toolchain, its extras name what evaluation and training import, and the
``fvsa-env`` console script runs from any directory.

The wheel is built once per test session (cargo reuses the release build of ``make
build``, so this takes seconds). The fresh venv gets the wheel and numpy only; for the main
job (which needs torch, ~5 GB) it then sees the development venv's third-party packages
*after* its own site-packages, so ``fvsa_env`` itself is the installed wheel's.
"""

from __future__ import annotations

import contextlib
import email
import importlib.metadata as md
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.helpers.common import ROOT, top_level_imports

#: the whole file is of the slow tier (it starts Ray, or builds and installs the wheel)
pytestmark = pytest.mark.slow


def _no_rust_env() -> dict[str, str]:
    """The environment without cargo/rustc on PATH (and no Python path leaking in)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    path = [
        p
        for p in env.get("PATH", "").split(os.pathsep)
        if p and not (Path(p) / "cargo").exists() and not (Path(p) / "rustc").exists()
    ]
    env["PATH"] = os.pathsep.join(path)
    env["CARGO_HOME"] = env["RUSTUP_HOME"] = "/nonexistent"
    return env


@pytest.fixture(scope="session")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    maturin = Path(sys.executable).with_name("maturin")
    assert maturin.exists(), "maturin is installed by make build"
    r = subprocess.run(
        [str(maturin), "build", "--release", "-q", "-o", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = out.glob("*.whl")
    return whl


@pytest.fixture(scope="session")
def fresh_venv(wheel, tmp_path_factory) -> Path:
    venv = tmp_path_factory.mktemp("venv") / "v"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    r = subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", str(wheel)],
        capture_output=True,
        text=True,
        env=_no_rust_env(),
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return venv


def _metadata(wheel: Path) -> email.message.Message:
    with zipfile.ZipFile(wheel) as z:
        name = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        return email.message_from_string(z.read(name).decode())


def test_wheel_is_abi3_and_carries_the_models(wheel):
    assert re.search(r"-cp310-abi3-", wheel.name), wheel.name
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    for f in (
        "fvsa_env/models/ppo_dnu_pentagon.zip",
        "fvsa_env/models/ppo_dnu_pentagon.json",
        "fvsa_env/models/student_waypoint.pt",
        "fvsa_env/models/student_waypoint.json",
        "fvsa_env/models/tuned_gains.json",
        "fvsa_env/py.typed",
        "fvsa_env/_core.pyi",
    ):
        assert f in names, f
    assert any(re.fullmatch(r"fvsa_env/_core\.abi3\.so|fvsa_env/_core\.pyd", n) for n in names)
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    with zipfile.ZipFile(wheel) as z:
        assert "fvsa-env=fvsa_env.__main__:main" in z.read(entry).decode().replace(" ", "")


def test_wheel_extras(wheel):
    meta = _metadata(wheel)
    extras = set(meta.get_all("Provides-Extra"))
    assert {"gym", "rl", "plot", "ray", "test"} <= extras
    reqs: dict[str, set[str]] = {}
    for r in meta.get_all("Requires-Dist"):
        m = re.search(r"extra == ['\"]([\w-]+)['\"]", r)
        name = re.match(r"[A-Za-z0-9_.\-]+", r).group(0).lower().replace("_", "-")
        reqs.setdefault(m.group(1) if m else "", set()).add(name)
    assert reqs[""] == {"numpy"}
    assert {"gymnasium", "pettingzoo"} <= reqs["gym"]
    assert "matplotlib" in reqs["plot"]
    assert {"gymnasium", "stable-baselines3", "scipy", "matplotlib"} <= reqs["rl"]
    assert "ray" in reqs["ray"]


def _closure(dist: str, extras: set[str]) -> set[str]:
    """Distribution names that ``pip install dist[extras]`` brings (from installed metadata)."""
    seen: set[str] = set()
    todo = [(dist, frozenset(extras))]
    while todo:
        name, ex = todo.pop()
        key = name.lower().replace("_", "-")
        if (key, ex) in seen:
            continue
        seen.add((key, ex))  # type: ignore[arg-type]
        try:
            requires = md.requires(name) or []
        except md.PackageNotFoundError:
            continue
        for r in requires:
            m = re.match(r"([A-Za-z0-9_.\-]+)(\[[^\]]*\])?", r)
            marker = r.split(";", 1)[1] if ";" in r else ""
            em = re.search(r"extra\s*==\s*['\"]([\w-]+)['\"]", marker)
            if em and em.group(1) not in ex:
                continue
            sub = {s.strip() for s in (m.group(2) or "[]")[1:-1].split(",") if s.strip()}
            todo.append((m.group(1), frozenset(sub)))
    return {k for k, _ in seen}  # type: ignore[misc]


#: What the [ray] extra covers instead (RLlib).
RAY_FILES = {"rllib.py", "ray_eval.py"}
#: What the [remote] extra covers instead (the clients of the environment server).
REMOTE_DIR = ROOT / "fvsa_env" / "remote"


def _needed(files: list[Path]) -> set[str]:
    """The distributions that the imports of ``files`` need (each must be installed)."""
    modules = set().union(*(top_level_imports(p) for p in files))
    stdlib = set(sys.stdlib_module_names) | set(sys.builtin_module_names)
    dists = md.packages_distributions()
    needed = set()
    for m in sorted(modules - stdlib - {"fvsa_env"}):
        assert m in dists, f"{m}: imported by the package but not installed"
        needed |= {d.lower().replace("_", "-") for d in dists[m]}
    return needed


def test_rl_extra_covers_everything_evaluation_and_training_import():
    files = [
        p
        for p in (ROOT / "fvsa_env").rglob("*.py")
        if p.name not in RAY_FILES and REMOTE_DIR not in p.parents
    ]
    files.append(ROOT / "examples" / "train_residual.py")
    needed = _needed(files)
    have = _closure("fvsa-env", {"rl"})
    missing = needed - have - {"fvsa-env"}
    assert not missing, f"imported by evaluation/training but not brought by [rl]: {missing}"
    assert {"scipy", "stable-baselines3", "torch", "gymnasium", "matplotlib"} <= needed


def test_remote_extra_covers_what_the_server_clients_import():
    needed = _needed(sorted(REMOTE_DIR.rglob("*.py")))
    have = _closure("fvsa-env", {"remote"})
    missing = needed - have - {"fvsa-env"}
    assert not missing, f"imported by fvsa_env.remote but not brought by [remote]: {missing}"
    assert {"dm-env-rpc", "grpcio", "gymnasium"} <= needed


def test_wheel_runs_in_a_fresh_venv_without_rust(fresh_venv, tmp_path):
    bin_ = fresh_venv / "bin"
    env = _no_rust_env()
    work = tmp_path / "elsewhere"  # not the repo: the installed package alone
    work.mkdir()
    scenario = ROOT / "examples" / "scenarios" / "fig3_one_obstacle.toml"
    shutil.copy(scenario, work / "s.toml")
    r = subprocess.run(
        [str(bin_ / "fvsa-env"), "simulate", "s.toml", "--json", "m.json", "-q"],
        cwd=work,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads((work / "m.json").read_text())
    assert doc["metrics"]["final_goal_error"] < 1e-2
    r = subprocess.run(
        [str(bin_ / "python"), "-c", "import fvsa_env, sys; print(fvsa_env.__file__)"],
        cwd=work,
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.stdout.strip().startswith(str(fresh_venv)), r.stdout
    # evaluate without its extra: one clear line naming what is missing, exit 2
    r = subprocess.run(
        [str(bin_ / "fvsa-env"), "evaluate", "--episodes", "2"],
        cwd=work,
        capture_output=True,
        text=True,
        env=env,
    )
    assert r.returncode == 2
    assert r.stderr.startswith("error: evaluate needs ") and "fvsa-env[rl]" in r.stderr
    assert "Traceback" not in r.stderr


@contextlib.contextmanager
def _dev_packages(fresh_venv: Path):
    """Third-party packages (torch, SB3, matplotlib, ...) from the development venv, after
    the fresh venv's own site-packages: ``fvsa_env`` stays the wheel's."""
    site = Path(
        subprocess.run(
            [
                str(fresh_venv / "bin" / "python"),
                "-c",
                "import site; print(site.getsitepackages()[0])",
            ],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    pth = site / "zz_dev_packages.pth"
    pth.write_text(sysconfig.get_paths()["purelib"] + "\n")
    try:
        yield
    finally:
        pth.unlink()


def test_console_script_runs_the_main_job_from_any_directory(fresh_venv, tmp_path):
    with _dev_packages(fresh_venv):
        _main_job(fresh_venv, tmp_path)


def _quick_start() -> tuple[str, list[str]]:
    """The README's quick start: its Python block and its shell commands, as written."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Quick start\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"^```(\w*)\n(.*?)^```", section, re.S | re.M)
    (code,) = [body for lang, body in blocks if lang == "python"]
    (sh,) = [body for lang, body in blocks if lang == "sh"]
    return code, [line for line in sh.splitlines() if line.strip()]


def test_the_wheel_carries_the_examples_the_readme_uses(wheel):
    from fvsa_env import scenarios

    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    for stem in scenarios.names():
        assert f"fvsa_env/scenarios/{stem}.toml" in names, stem
    assert "fvsa_env/scenarios/__init__.py" in names
    assert "fvsa_env/examples/my_controller.py" in names


def test_readme_quick_start_runs_from_the_wheel_in_an_empty_directory(fresh_venv, tmp_path):
    code, commands = _quick_start()
    assert "Scenario.load(" in code and commands
    work = tmp_path / "empty"  # no clone, no examples/: what the wheel installed alone
    work.mkdir()
    py = str(fresh_venv / "bin" / "python")
    env = _no_rust_env()

    def run(*argv: str, timeout: int = 300) -> subprocess.CompletedProcess:
        return subprocess.run(
            [py, *argv], cwd=work, capture_output=True, text=True, env=env, timeout=timeout
        )

    with _dev_packages(fresh_venv):
        r = run("-c", code + "\nprint(fvsa_env.__file__)")
        assert r.returncode == 0, r.stderr[-3000:]
        assert r.stdout.strip().splitlines()[-1].startswith(str(fresh_venv)), r.stdout
        for line in commands:
            argv = shlex.split(line)
            assert argv[0] == "python", line  # the README's commands, run by the wheel's python
            r = run(*argv[1:], timeout=600)
            assert r.returncode == 0, (line, r.stderr[-3000:])
        # the outputs the quick start names, written into the empty directory
        for f in ("fig3.png", "m.json", "rollout.npz"):
            assert (work / f).is_file(), f
        # the shipped example controller, by the name the docs give it
        controller = "fvsa_env.examples.my_controller:same_turn"
        r = run(
            "-m",
            "fvsa_env",
            "evaluate",
            "--controllers",
            controller,
            "--scenario",
            "fig3",
            "--no-progress",
        )
        assert r.returncode == 0, r.stderr[-3000:]


def _main_job(fresh_venv: Path, tmp_path: Path) -> None:
    work = tmp_path / "anywhere"
    work.mkdir()
    r = subprocess.run(
        [
            str(fresh_venv / "bin" / "fvsa-env"),
            "evaluate",
            "--episodes",
            "4",
            "--num-envs",
            "4",
            "--no-progress",
            "--out",
            "out",
        ],
        cwd=work,
        capture_output=True,
        text=True,
        env=_no_rust_env(),
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((work / "out" / "results.json").read_text())
    assert set(doc["controllers"]) == {"analytic", "learned", "no-avoid"}
    assert all((work / "out" / f).exists() for f in ("episodes.csv", "rates.png"))
    r = subprocess.run(
        [str(fresh_venv / "bin" / "python"), "-c", "import fvsa_env; print(fvsa_env.__file__)"],
        cwd=work,
        capture_output=True,
        text=True,
        env=_no_rust_env(),
    )
    assert r.stdout.strip().startswith(str(fresh_venv)), r.stdout
