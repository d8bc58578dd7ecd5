"""The command line: ``python -m fvsa_env simulate ...`` and its error handling."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fvsa_env import Scenario
from fvsa_env import __main__ as cli
from tests.helpers.common import SCENARIOS, run_cli

FIG3 = SCENARIOS / "fig3_one_obstacle.toml"
FIG2 = SCENARIOS / "fig2_recovery.toml"


def _strict_json(text: str):
    def reject(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=reject)


def test_simulate_writes_everything(tmp_path, capsys):
    npz, js, png = tmp_path / "r.npz", tmp_path / "sub" / "m.json", tmp_path / "f.png"
    code = cli.main(
        ["simulate", str(FIG3), "--out", str(npz), "--json", str(js), "--plot", str(png)]
    )
    out = capsys.readouterr()
    assert code == 0, out.err
    # the table
    assert "fig3-one-obstacle" in out.out
    for key in (
        "final_goal_error",
        "min_clearance_coleaders",
        "min_pair_distance",
        "time_to_converge",
        "obstacle_contacts",
    ):
        assert key in out.out
    lines = out.out.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("metric"))
    value_col = lines[header].index("value") + len("value")
    rows = [line for line in lines[header + 2 :] if line and not line.startswith("wrote")]
    assert len(rows) >= 10
    # values are right-aligned in one column
    assert all(len(r) >= value_col and r[value_col - 1] != " " for r in rows)
    # the rollout
    with np.load(npz) as z:
        assert z["positions"].shape == (401, 5, 2)
        assert z["t"][-1] == pytest.approx(20.0)
        metrics = json.loads(str(z["metrics"]))
        assert metrics["obstacle_contacts"] == 0
    # the metrics JSON
    doc = _strict_json(js.read_text())
    assert doc["name"] == "fig3-one-obstacle"
    assert doc["metrics"]["min_clearance_coleaders"] > 0
    assert doc["metrics"]["final_goal_error"] == pytest.approx(metrics["final_goal_error"])
    assert doc["coleaders"] == [0, 2, 3, 4]
    assert doc["null_means"] == {}
    # the figure
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_json_has_no_infinity(tmp_path, capsys):
    js = tmp_path / "m.json"
    assert cli.main(["simulate", str(FIG2), "--json", str(js), "--quiet"]) == 0
    assert capsys.readouterr().out == ""
    text = js.read_text()
    assert "Infinity" not in text and "NaN" not in text
    doc = _strict_json(text)
    # no obstacles: the clearances are +inf, written as null, and explained
    for k in ("min_obstacle_clearance", "min_clearance_coleaders", "min_clearance_interior"):
        assert doc["metrics"][k] is None
        assert "inf" in doc["null_means"][k]
    assert doc["metrics"]["time_to_converge"] is not None


def test_overrides(tmp_path, capsys):
    npz = tmp_path / "r.npz"
    assert (
        cli.main(["simulate", str(FIG3), "--duration", "2", "--dt", "0.1", "--out", str(npz)]) == 0
    )
    assert "20 steps of 0.1 s" in capsys.readouterr().out
    with np.load(npz) as z:
        assert np.array_equal(z["t"], np.arange(21) * 0.1)


def test_json_scenario_file(tmp_path, capsys):
    from fvsa_env import Scenario

    p = tmp_path / "s.json"
    Scenario.load(FIG3).save(p)
    assert cli.main(["simulate", str(p)]) == 0
    assert "min_clearance_coleaders" in capsys.readouterr().out


BAD = [
    ("[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\nstifness = 5500.0\n", "formation.stifness"),
    ("[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\nmass = -1.0\n", "formation.mass"),
    (
        "[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\n[controller]\nnu_gain = 'ten'\n",
        "controller.nu_gain",
    ),
    ("[formation]\nshape = [[0.0, 0.0]]\n", "formation.shape"),
    (
        "[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\n[[obstacles]]\ncenter = [0.5, 0.5]\nradius = 0.1\n",
        "obstacles[0]",
    ),
    ("[formation\n", "toml"),
]


@pytest.mark.parametrize(("text", "key"), BAD, ids=[b[1] for b in BAD])
def test_bad_scenario_exit_code_2(tmp_path, capsys, text, key):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    out_npz = tmp_path / "never.npz"
    code = cli.main(["simulate", str(p), "--out", str(out_npz)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: ")
    assert key.lower() in err.lower()
    assert "Traceback" not in err
    assert not out_npz.exists()


def test_simulate_takes_a_shipped_scenario_by_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # an empty directory: the name is the package's file
    assert cli.main(["simulate", "fig3", "--json", "m.json", "-q"]) == 0
    by_name = json.loads((tmp_path / "m.json").read_text())
    assert cli.main(["simulate", str(FIG3), "--json", "f.json", "-q"]) == 0
    by_path = json.loads((tmp_path / "f.json").read_text())
    assert by_name["metrics"] == by_path["metrics"] and by_name["name"] == "fig3-one-obstacle"
    assert cli.main(["simulate", "fig7"]) == 2
    assert "'fig7': no such file, and no shipped scenario" in capsys.readouterr().err
    assert cli.main(["simulate", "--help"]) == 0
    assert "fig2, fig3, fig4, fig5" in " ".join(capsys.readouterr().out.split())


def test_missing_file_and_bad_arguments(tmp_path, capsys):
    assert cli.main(["simulate", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml': no such file" in capsys.readouterr().err
    assert cli.main(["simulate", str(FIG3), "--dt", "-1"]) == 2
    assert "--dt" in capsys.readouterr().err
    assert cli.main(["simulate", str(FIG3), "--dt", "50"]) == 2  # dt > duration: the engine says
    assert "dt" in capsys.readouterr().err
    assert cli.main([]) == 2
    capsys.readouterr()
    assert cli.main(["--help"]) == 0
    assert "simulate" in capsys.readouterr().out


def test_commands_plug_in(capsys):
    """A new sub-command is two functions and one register() call."""
    seen = {}

    def add_arguments(p):
        p.add_argument("--level", type=int, default=1)

    def run(args):
        seen["level"] = args.level
        if args.level < 0:
            raise ValueError("level: must be >= 0, got -1")
        print("ran")
        return 0

    cli.register(cli.Command("dummy", "a test command", add_arguments, run))
    try:
        assert cli.main(["dummy", "--level", "3"]) == 0
        assert seen["level"] == 3
        assert "ran" in capsys.readouterr().out
        assert cli.main(["dummy", "--level", "-1"]) == 2
        assert capsys.readouterr().err == "error: level: must be >= 0, got -1\n"
    finally:
        del cli.COMMANDS["dummy"]


def test_python_dash_m(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[formation]\nshape = [[0.0, 0.0], [1.0, 1.0]]\nstifness = 1.0\n")
    ok = run_cli("simulate", FIG2, "--duration", "1")
    assert ok.returncode == 0, ok.stderr
    assert "final_goal_error" in ok.stdout
    ko = run_cli("simulate", bad)
    assert ko.returncode == 2
    assert "formation.stifness" in ko.stderr and "Traceback" not in ko.stderr


def test_an_output_that_is_an_input_or_another_output_is_refused(tmp_path, capsys):
    scen = tmp_path / "s.json"
    Scenario.load(FIG3).save(scen)
    before = scen.read_bytes()
    (tmp_path / "link.json").symlink_to(scen)
    x = tmp_path / "x.npz"
    for args, flags in [
        (["--json", scen], ("--json", "the scenario")),
        (["--json", tmp_path / "link.json"], ("--json", "the scenario")),
        (["--out", x, "--json", x], ("--json", "--out")),
        (["--out", tmp_path / "x", "--plot", x], ("--plot", "--out")),  # --out writes x.npz
        (
            ["--json", tmp_path / "m.json", "--plot", tmp_path / "." / "m.json"],
            ("--plot", "--json"),
        ),
    ]:
        code = cli.main(["simulate", str(scen), *map(str, args), "--quiet"])
        err = capsys.readouterr().err
        assert code == 2, err
        assert all(f in err for f in flags), err
    assert scen.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "s.json"]
    code = cli.main(["evaluate", "--episodes", "1", "--json", str(x), "--csv", str(x)])
    err = capsys.readouterr().err
    assert code == 2 and "--csv" in err and "--json" in err, err
    assert not x.exists()


def test_help_lists_every_command_and_every_controller_one_line_each(capsys, monkeypatch):
    from fvsa_env.controllers import CONTROLLERS, DEPRECATED

    monkeypatch.setenv("COLUMNS", "80")  # a plain terminal
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    lines = out.split("positional arguments:", 1)[1].split("\n\n", 1)[0].splitlines()
    for name, cmd in cli.COMMANDS.items():
        (line,) = [ln for ln in lines if ln.split()[:1] == [name]]
        assert " ".join(line.split()[1:]) == cmd.help, line
        assert name in out.split("\n\n", 2)[1], "named in the description too"
    assert cli.main(["evaluate", "--help"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for name, what in CONTROLLERS.items():
        (line,) = [ln for ln in lines if ln.split()[:1] == [name]]
        assert " ".join(line.split()[1:]) == " ".join(what.split()), name
    for old, new in DEPRECATED.items():
        (line,) = [ln for ln in lines if ln.split()[:1] == [old]]
        assert new in line, line
