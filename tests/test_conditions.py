"""The named benchmark conditions: their keywords, ``evaluate --condition``, the grid of
controllers × conditions and the gain sweep under a condition (all at tiny sizes)."""

from __future__ import annotations

import csv
import json
import runpy
import sys

import pytest

pytest.importorskip("scipy")

from fvsa_env import benchmark as ev  # noqa: E402
from fvsa_env import gains  # noqa: E402
from fvsa_env.__main__ import main  # noqa: E402
from fvsa_env.conditions import CONDITIONS, KEYWORD_UNITS, condition  # noqa: E402
from fvsa_env.controllers import resolve  # noqa: E402
from fvsa_env.envs.single import FVSAEnv  # noqa: E402
from fvsa_env.envs.vector import FVSAVectorEnv  # noqa: E402
from tests.helpers.common import ROOT  # noqa: E402

#: a tiny run: 3 sparse fields, 100 steps (5 s)
TINY = dict(field="sparse", num_envs=3, max_episode_steps=100, progress=False, episodes=3)


def test_the_conditions_are_the_documented_ones_and_their_keywords_validate():
    assert list(CONDITIONS) == [
        "clean",
        "sensing-5m",
        "noisy",
        "disturbed",
        "saturated",
        "randomized",
        "realistic",
    ]
    assert CONDITIONS["clean"].env_kwargs == {}
    union: dict = {}
    for name, c in CONDITIONS.items():
        assert c.name == name and c.meaning
        assert set(c.env_kwargs) <= set(KEYWORD_UNITS)
        if name not in ("clean", "realistic"):
            assert c.env_kwargs and not set(c.env_kwargs) & set(union)
            union |= c.env_kwargs
        FVSAEnv(**c.env_kwargs).reset(seed=0)  # every keyword is the engine's, in range
        FVSAVectorEnv(2, **c.env_kwargs).close()
    assert CONDITIONS["realistic"].env_kwargs == union
    assert CONDITIONS["sensing-5m"].env_kwargs == {"sensing_range": 5.0}
    with pytest.raises(ValueError, match="unknown condition 'windy'.*clean, sensing-5m"):
        condition("windy")


def test_the_readme_tables_the_conditions_as_the_module_has_them():
    from fvsa_env.conditions import markdown_rows

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Benchmark conditions", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    assert "\n".join(rows) == markdown_rows()


def _without_condition(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "condition"} for r in records]


def test_clean_reproduces_the_records_of_a_run_without_a_condition():
    plain = ev.evaluate(["analytic", "no-avoid"], **TINY)
    clean = ev.evaluate(["analytic", "no-avoid"], condition="clean", **TINY)
    assert all(r["condition"] == "clean" for r in clean["episodes"])
    assert _without_condition(clean["episodes"]) == plain["episodes"]
    assert clean["controllers"] == plain["controllers"]
    assert clean["paired"] == plain["paired"]
    cfg = dict(clean["config"])
    assert cfg.pop("condition")["env_kwargs"] == {}
    assert cfg == plain["config"]
    assert "condition" not in plain["config"]


def test_a_condition_reaches_every_controller_and_changes_the_episodes():
    noisy = ev.evaluate(["analytic", "no-avoid"], condition="noisy", **TINY)
    plain = ev.evaluate(["analytic", "no-avoid"], **TINY)
    kw = CONDITIONS["noisy"].env_kwargs
    for name, env_kwargs in noisy["config"]["env_kwargs"].items():
        assert kw.items() <= env_kwargs.items(), name
    # the action noise acts on the analytic law's zero residual too
    assert _without_condition(noisy["episodes"]) != plain["episodes"]
    cond = noisy["config"]["condition"]
    assert cond["name"] == "noisy" and cond["env_kwargs"] == kw
    # every controller alike: the planner too, and an override of a condition key is refused
    assert kw.items() <= resolve("planner", condition="noisy").env_kwargs.items()
    for spec in ("analytic[u_max=5]", "mine=analytic[u_max=5]"):
        with pytest.raises(ValueError, match="sets u_max, which condition saturated sets"):
            resolve(spec, condition="saturated")


def test_evaluate_cli_records_the_condition(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["evaluate", "--controllers", "analytic", "--episodes", "2", "--num-envs", "2"]
    # wedge/sparse: a preset no gain sweep under a condition covered
    argv += ["--formation", "wedge", "--field", "sparse", "--max-episode-steps", "40"]
    argv += ["--no-progress"]
    assert main([*argv, "--condition", "disturbed", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "condition disturbed: disturbance_std = 0.2 m/s², disturbance_hold = 1 s" in text
    assert "analytic gains under it: tuned for wedge/sparse; none tuned under condition" in text
    doc = json.loads((out / "results.json").read_text())
    assert doc["config"]["condition"]["name"] == "disturbed"
    with open(out / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and {r["condition"] for r in rows} == {"disturbed"}
    # a resumed run must be of the same condition (it is one of the run's arguments)
    from fvsa_env.benchmark.rundir import RESULT_ARGUMENTS

    assert RESULT_ARGUMENTS["condition"] == "--condition"
    assert main([*argv, "--condition", "moist"]) == 2
    assert "invalid choice: 'moist'" in capsys.readouterr().err


def test_the_analytic_law_takes_the_gains_tuned_under_the_condition(tmp_path, monkeypatch):
    monkeypatch.setattr(gains, "TUNED_GAINS", tmp_path / "tuned_gains.json")
    path = gains.condition_gains_file("noisy")
    assert path == tmp_path / "tuned_gains_noisy.json"
    assert gains.condition_gains_file("clean") == tmp_path / "tuned_gains.json"
    clean = resolve("analytic", "pentagon", "sparse")
    # no file yet: the clean tuned gains, and the description says so
    c = resolve("analytic", "pentagon", "sparse", condition="noisy")
    assert {k: c.env_kwargs[k] for k in ("nu_gain", "alpha", "b")} == {
        k: clean.env_kwargs[k] for k in ("nu_gain", "alpha", "b")
    }
    assert "none tuned under condition noisy" in c.description
    path.write_text(json.dumps({"pentagon/sparse": {"nu_gain": 7.0, "alpha": 2.0, "b": 2.0}}))
    c = resolve("analytic", "pentagon", "sparse", condition="noisy")
    assert (c.env_kwargs["nu_gain"], c.env_kwargs["alpha"], c.env_kwargs["b"]) == (7.0, 2.0, 2.0)
    assert "under condition noisy (models/tuned_gains_noisy.json)" in c.description
    # the other analytic variants share the law; the planner and a preset not swept do not
    assert resolve("no-avoid", "pentagon", "sparse", condition="noisy").env_kwargs["b"] == 2.0
    planner = resolve("planner", "pentagon", "sparse", condition="noisy")
    assert planner.env_kwargs["nu_gain"] == clean.env_kwargs["nu_gain"]
    other = resolve("analytic", "pentagon", "dense", condition="noisy")
    assert other.env_kwargs["nu_gain"] == gains.tuned_gains("pentagon", "dense")["nu_gain"]
    rep = ev.evaluate(["analytic"], condition="noisy", **(TINY | {"episodes": 1}))
    assert "under condition noisy" in rep["config"]["condition"]["analytic_gains"]
    assert rep["config"]["env_kwargs"]["analytic"]["nu_gain"] == 7.0


def _run_script(script: str, *args: str, monkeypatch) -> None:
    monkeypatch.setattr(sys, "argv", [script, *args])
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    try:
        runpy.run_path(str(ROOT / script), run_name="__main__")
    except SystemExit as e:
        assert e.code in (0, None)


def test_evaluate_grid_tables_controllers_by_conditions(tmp_path, monkeypatch, capsys):
    out = tmp_path / "grid.json"
    args = ["--presets", "pentagon/sparse", "--controllers", "analytic,no-avoid"]
    args += ["--episodes", "2", "--threads", "1", "--no-all-avoid", "--json", str(out)]
    _run_script(
        "examples/evaluate_grid.py",
        *args,
        "--conditions",
        "clean,saturated",
        "--markdown",
        "--figure",
        str(tmp_path / "conditions.png"),
        monkeypatch=monkeypatch,
    )
    text = capsys.readouterr().out
    assert "pentagon/sparse: success % under each condition" in text
    assert "| controller | clean | saturated |" in text
    assert (
        "**1 preset** (pentagon/sparse)" in text
        and "| preset | controller: safe / reached (%) | clean | saturated |" in text
    )
    assert (tmp_path / "conditions.png").stat().st_size > 10_000
    doc = json.loads(out.read_text())
    assert doc["config"]["conditions"] == ["clean", "saturated"]
    assert doc["config"]["condition_env_kwargs"]["saturated"] == {"u_max": 2.0}
    for name, grid in doc["conditions"].items():
        entry = grid["presets"]["pentagon/sparse"]
        assert set(entry["controllers"]) == {"analytic", "no-avoid"}
        # paired within the condition: the same fields for both controllers
        (test,) = entry["paired"]
        assert test["episodes"] == 2 and grid["config"]["condition"] == name
    # clean is the grid without a condition, outcome for outcome
    from fvsa_env.benchmark import grid as pg

    plain = pg.run_grid(
        ["pentagon/sparse"], ["analytic", "no-avoid"], episodes=2, threads=1,
        all_avoid_where_interior=False,
    )  # fmt: skip
    assert (
        doc["conditions"]["clean"]["presets"]["pentagon/sparse"]["outcomes"]
        == (plain["presets"]["pentagon/sparse"]["outcomes"])
    )
    # the tables of the JSON again
    _run_script("examples/evaluate_grid.py", "--from-json", str(out), monkeypatch=monkeypatch)
    assert "pentagon/sparse: success % under each condition" in capsys.readouterr().out


def test_sweep_gain_under_a_condition_writes_its_own_file(tmp_path, monkeypatch):
    assert gains.condition_gains_file("sensing-5m").name == "tuned_gains_sensing-5m.json"
    write = tmp_path / "tuned_gains_sensing-5m.json"
    args = ["--condition", "sensing-5m", "--presets", "pentagon/sparse", "--episodes", "2"]
    args += ["--gains", "5,20", "--alphas", "1", "--write", str(write)]
    args += ["--out", str(tmp_path / "sweep"), "--figure", str(tmp_path / "sweep.png")]
    _run_script("examples/sweep_gain.py", *args, monkeypatch=monkeypatch)
    table = json.loads(write.read_text())
    entry = table["pentagon/sparse"]
    assert entry["condition"] == "sensing-5m"
    assert entry["condition_env_kwargs"] == {"sensing_range": 5.0}
    assert entry["nu_gain"] in (5.0, 20.0) and entry["validation_episodes"] == 2
    assert "default" not in table  # a condition's table falls back to the clean one
    assert (tmp_path / "sweep" / "gain_sweep.csv").exists() and (tmp_path / "sweep.png").exists()


def _entry(rates: dict[str, float], p: float) -> dict:
    controllers = {
        n: {"success_rate": r, "safe_rate": min(1.0, r + 0.1), "reached_rate": r}
        for n, r in rates.items()
    }
    paired = [
        {"a": "analytic", "b": n, "p_value": p, "only_a_succeeds": 1, "only_b_succeeds": 9}
        for n in rates
        if n != "analytic"
    ]
    return {"controllers": controllers, "paired": paired}


def test_the_condition_summary_counts_presets_won_and_lost_and_says_where_a_controller_sat_out():
    from fvsa_env.benchmark import grid as pg

    report = {
        "conditions": {
            "clean": {
                "presets": {
                    "a/x": _entry({"analytic": 0.2, "learned": 0.8, "special": 0.6}, 0.001),
                    "b/x": _entry({"analytic": 0.5, "learned": 0.4}, 0.01),
                }
            },
            "noisy": {
                "presets": {
                    "a/x": _entry({"analytic": 0.2, "learned": 0.3, "special": 0.1}, 0.2),
                    "b/x": _entry({"analytic": 0.5, "learned": 0.6}, 0.3),
                }
            },
        }
    }
    head, *rows = pg.condition_summary_rows(report)
    assert head == ["controller", "clean", "noisy"]
    by = {r[0]: r[1:] for r in rows}
    assert by["analytic"] == ["35.0", "35.0"]
    assert by["learned"] == ["60.0 (1↑ 1↓)", "45.0 (0↑ 0↓)"]  # p ≥ 0.05 counts neither way
    assert by["special"] == ["60.0 (1↑ 0↓) [1 preset]", "10.0 (0↑ 0↓) [1 preset]"]
    safe = pg.condition_rate_rows(report, "a/x")
    assert safe[1] == ["analytic", "30.0 / 20.0", "30.0 / 20.0"]
