"""What several test files share: repository paths, small scenarios, subprocess runners."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from fvsa_env import Scenario, _core, simulate
from fvsa_env.envs.single import FVSAEnv

ROOT = Path(__file__).resolve().parents[2]
#: The example scenario files: package data (fvsa_env.scenarios), which examples/scenarios/
#: links to.
SCENARIOS = ROOT / "fvsa_env" / "scenarios"

#: The env keywords' defaults, as the engine owns them.
ENV_DEFAULTS = _core.env_defaults()
#: A random field's duration (s; every field preset lasts as long).
FIELD_DURATION = Scenario.random(0, field=ENV_DEFAULTS["field"]).duration
#: Steps of an episode at the defaults: the field's duration at the default dt.
EPISODE_STEPS = round(FIELD_DURATION / ENV_DEFAULTS["dt"])
#: Observation width of one co-leader slot at the defaults (it grows with k_obstacles).
OBS_PER_SLOT = FVSAEnv().obs_per_slot


def obs_shape(**kw) -> tuple[int, ...]:
    """The observation shape of ``FVSA-v0`` with keywords ``kw``."""
    return FVSAEnv(**kw).observation_space.shape


#: An irregular five-agent shape (four on its hull, one interior).
PENTAGON = [[0.0, 0.0], [1.0, 0.6], [2.1, -0.3], [0.6, 1.9], [1.5, 1.2]]


def collision_scenario() -> Scenario:
    """A pentagon driven straight (avoid = none) into an obstacle on its path."""
    return Scenario.from_dict(
        {
            "formation": {
                "shape": [[0.0, 1.0], [0.95, 0.31], [0.59, -0.81], [-0.59, -0.81], [-0.95, 0.31]]
            },
            "start": {"center": [-10.0, 0.0]},
            "goal": {"center": [0.0, 0.0]},
            "obstacles": [{"center": [-5.0, 0.0], "radius": 0.8}],
            "controller": {"avoid": "none"},
        }
    )


def assert_saved_scenario_replays(s: Scenario, path: Path, duration: float) -> None:
    """``s`` saved to ``path`` (TOML or JSON by its suffix) loads back equal, and the two
    simulate to the same trajectory, bit for bit."""
    s.save(path)
    loaded = Scenario.load(path)
    assert loaded == s
    a, b = simulate(s, duration=duration), simulate(loaded, duration=duration)
    assert np.array_equal(a.positions, b.positions)
    assert np.array_equal(a.velocities, b.velocities)


def run_python(
    code: str, *, env: dict[str, str] | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    """``python -c code`` (dedented) in a fresh interpreter from the repository root, with
    ``env`` added to the environment; output captured as text."""
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        env={**os.environ, **(env or {})},
    )


def run_cli(*args: object, timeout: float = 240) -> subprocess.CompletedProcess:
    """``python -m fvsa_env *args`` from the repository root; output captured as text."""
    return subprocess.run(
        [sys.executable, "-m", "fvsa_env", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )


def top_level_imports(path: Path) -> set[str]:
    """Top-level names of every module the file ``path`` imports (also inside functions;
    relative imports left out)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def plotted_figures(report: dict, out: Path, n_fields: int = 2) -> tuple[list[Path], dict]:
    """The benchmark's figures of ``report``: the files make_plots writes into ``out``, and
    each matplotlib figure by file name, kept as it was saved."""
    import pytest

    from fvsa_env import benchmark as ev
    from fvsa_env.benchmark import plots

    captured = {}
    real = plots.save_figure

    def keep(fig, path, **kw):
        captured[Path(path).name] = fig
        return real(fig, path, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(plots, "save_figure", keep)
    try:
        files = ev.make_plots(report, out, n_fields=n_fields)
    finally:
        mp.undo()
    return files, captured
