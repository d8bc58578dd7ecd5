"""``evaluate --out DIR``: a run directory that is never written over, keeps the episodes of
an interrupted run (Ctrl-C or SIGTERM) and continues them with ``--resume`` to the bytes an
uninterrupted run writes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("scipy")
pytest.importorskip("matplotlib")

from fvsa_env import __main__ as cli  # noqa: E402
from fvsa_env.benchmark import PLOT_FILES  # noqa: E402
from tests.helpers.common import ROOT  # noqa: E402

#: a controller that takes 2 ms a step (tests/helpers/controllers.py), so that a run lasts
#: long enough to be interrupted, and the analytic law; waves of 3 fields (8 fields: the
#: last wave padded), so an interrupted wave is played again whole on resume
RUN = [
    "evaluate",
    "--controllers",
    "tests.helpers.controllers:paced,analytic",
    "--episodes",
    "8",
    "--num-envs",
    "3",
    "--max-episode-steps",
    "200",
    "--field",
    "sparse",
    "--no-progress",
]
TOTAL = 16
FINAL = sorted(["results.json", "episodes.csv", *PLOT_FILES])


def _rows(csv: Path) -> int:
    """Complete data rows of a streamed CSV."""
    if not csv.exists():
        return 0
    text = csv.read_text()
    return max(text[: text.rfind("\n") + 1].count("\n") - 1, 0)


def _interrupt(
    out: Path, sig: int, rows: int, *extra: str
) -> tuple[subprocess.CompletedProcess, float]:
    """Run ``RUN --out out`` in a subprocess, send ``sig`` once ``rows`` episodes are in its
    CSV; returns the finished process and the seconds from the signal to its exit."""
    p = subprocess.Popen(
        [sys.executable, "-m", "fvsa_env", *RUN, "--out", str(out), *extra],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300
        while _rows(out / "episodes.csv") < rows:
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "no episode ended in 300 s"
            time.sleep(0.01)
        t0 = time.monotonic()
        p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=60)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr), took


def test_interrupted_runs_keep_their_episodes_and_resume_to_the_same_bytes(tmp_path, capsys):
    ref = tmp_path / "ref"
    assert cli.main([*RUN, "--out", str(ref)]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in ref.iterdir()) == FINAL  # no manifest left

    run = tmp_path / "run"
    # Ctrl-C once two episodes are in: it stops within 2 s and says what it kept
    r, took = _interrupt(run, signal.SIGINT, 2)
    assert r.returncode == 130, r.stderr
    assert took < 2.0, took
    kept = _rows(run / "episodes.csv")
    assert kept >= 2
    assert r.stderr.strip().splitlines()[-1] == (
        f"error: interrupted: kept {kept} of {TOTAL} episodes in {run / 'episodes.csv'}; "
        "the same command with --resume continues the run"
    )
    assert sorted(p.name for p in run.iterdir()) == ["episodes.csv", "resume.json"]
    # the same command again is refused: the run is never written over
    assert cli.main([*RUN, "--out", str(run)]) == 2
    assert "not empty" in capsys.readouterr().err
    # resumed, then stopped by SIGTERM three episodes later: kept again
    r, took = _interrupt(run, signal.SIGTERM, kept + 3, "--resume")
    assert r.returncode == 143, r.stderr
    assert took < 2.0, took
    assert f"resuming the run in {run}: {kept} of {TOTAL} episodes kept" in r.stderr
    again = _rows(run / "episodes.csv")
    assert again >= kept + 3
    assert f"error: interrupted (SIGTERM): kept {again} of {TOTAL} episodes" in r.stderr
    # resumed to the end: every final file is the uninterrupted run's, byte for byte
    assert cli.main([*RUN, "--out", str(run), "--resume"]) == 0
    assert f"{again} of {TOTAL} episodes kept" in capsys.readouterr().err
    assert sorted(p.name for p in run.iterdir()) == FINAL
    for name in FINAL:
        assert (run / name).read_bytes() == (ref / name).read_bytes(), name
    # a finished run has nothing to resume
    assert cli.main([*RUN, "--out", str(run), "--resume"]) == 2
    assert "holds a finished run" in capsys.readouterr().err


def test_a_resumed_run_must_be_the_same_run(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    manifest = {
        "format": "fvsa-env evaluate run 1",
        "arguments": {
            "controllers": "tests.helpers.controllers:paced,analytic",
            "scenario": None,
            "scenario_digests": None,
            "episodes": 8,
            "seed": 2_000_000,
            "field": "sparse",
            "formation": "pentagon",
            "n_agents": None,
            "num_envs": 3,
            "max_episode_steps": 200,
        },
    }
    (run / "resume.json").write_text(json.dumps(manifest))
    other = [*RUN[:4], "9", *RUN[5:]]  # --episodes 9
    assert cli.main([*other, "--out", str(run), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "holds a run with --episodes 8, and this command gives 9" in err
    assert cli.main([*RUN, "--out", str(run), "--resume", "--overwrite"]) == 2
    assert "give one" in capsys.readouterr().err
    assert cli.main([*RUN, "--resume"]) == 2
    assert "--resume: needs --out DIR" in capsys.readouterr().err
    (run / "resume.json").unlink()
    (run / "notes.txt").write_text("mine")
    assert cli.main([*RUN, "--out", str(run), "--resume"]) == 2
    assert "holds no run of evaluate" in capsys.readouterr().err
    assert sorted(p.name for p in run.iterdir()) == ["notes.txt"]


def test_overwrite_replaces_the_run_and_leaves_other_files(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    for name in ("results.json", "fields_grid.png", "notes.txt"):
        (run / name).write_text("old")
    (run / "results.json").chmod(0o444)  # read-only: replaced only with --overwrite
    fig = ROOT / "fvsa_env" / "scenarios" / "fig3_one_obstacle.toml"
    args = ["evaluate", "--controllers", "analytic", "--scenario", str(fig), "--no-progress"]
    assert cli.main([*args, "--out", str(run)]) == 2
    assert "not empty (fields_grid.png, notes.txt, results.json)" in capsys.readouterr().err
    assert cli.main([*args, "--out", str(run), "--overwrite"]) == 0
    capsys.readouterr()
    # a scenario run draws no fields grid: the old one is gone, the user's notes stay
    names = sorted(p.name for p in run.iterdir())
    assert names == ["clearance_hist.png", "episodes.csv", "notes.txt", "rates.png", "results.json"]
    assert json.loads((run / "results.json").read_text())["config"]["scenarios"] == [str(fig)]
    assert (run / "notes.txt").read_text() == "old"


def test_an_interrupted_run_that_kept_nothing_leaves_nothing(tmp_path, capsys, monkeypatch):
    import fvsa_env.benchmark as ev

    def stopped(**kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(ev, "evaluate", stopped)
    run = tmp_path / "new" / "run"
    assert cli.main([*RUN, "--out", str(run)]) == 130
    assert capsys.readouterr().err.strip() == (
        f"error: interrupted before any episode ended: nothing kept ({run} removed)"
    )
    assert not run.parent.exists()  # the folders the run made, all of them
    # a bad controller name: refused before any episode, and nothing left either
    monkeypatch.undo()
    assert cli.main(["evaluate", "--controllers", "bogus", "--out", str(run)]) == 2
    assert "unknown controller 'bogus'" in capsys.readouterr().err
    assert not run.parent.exists()
