"""The controller protocol and every entry point that takes a controller: the names, old
names, labels and overrides; ``fvsa_env.simulate`` and ``fvsa-env simulate``; the benchmark
on scenario files and on a field given as parameters; the env wrapper."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytest.importorskip("scipy")

import fvsa_env  # noqa: E402
from fvsa_env import _core, observation  # noqa: E402
from fvsa_env.benchmark import evaluate, run_episodes  # noqa: E402
from fvsa_env.controllers import CONTROLLERS, ControlledEnv, resolve  # noqa: E402
from tests.helpers.common import SCENARIOS, run_cli  # noqa: E402

PRESET = {"formation": "pentagon", "field": "medium"}
#: every name of the table that needs no path or module
NAMED = [n for n in CONTROLLERS if n.replace("-", "").isalpha()]


def test_the_table_names_every_kind_and_each_name_resolves_and_plays():
    assert {"analytic", "planner", "student-waypoint", "learned", "ppo-dnu-pentagon"} <= set(NAMED)
    for name in NAMED:
        c = resolve(name, **PRESET)
        assert c.name == name and c.description
        recs = run_episodes(c, range(2_000_000, 2_000_002), PRESET, num_envs=2)
        assert [r["controller"] for r in recs] == [name, name]


def test_learned_is_the_shipped_student_waypoint():
    a, b = resolve("learned", **PRESET), resolve("student-waypoint", **PRESET)
    assert a.env_kwargs == b.env_kwargs
    ra = run_episodes(a, range(2_000_000, 2_000_003), PRESET, num_envs=3)
    rb = run_episodes(b, range(2_000_000, 2_000_003), PRESET, num_envs=3)
    for x, y in zip(ra, rb, strict=True):
        assert {**x, "controller": ""} == {**y, "controller": ""}


def test_old_names_warn_and_are_the_new_ones():
    with pytest.warns(DeprecationWarning, match="'learned-pentagon' is now called"):
        old = resolve("learned-pentagon", **PRESET)
    new = resolve("ppo-dnu-pentagon", **PRESET)
    assert old.env_kwargs == new.env_kwargs
    obs = np.random.default_rng(0).uniform(-1, 1, (3, 160)).astype(np.float32)
    np.testing.assert_array_equal(old.act(obs), new.act(obs))


def test_labels_and_overrides():
    c = resolve("mine=analytic[nu_gain=40]", **PRESET)
    assert c.name == "mine" and c.env_kwargs["nu_gain"] == 40
    with pytest.raises(ValueError, match="unknown controller 'nothing'"):
        resolve("nothing", **PRESET)
    with pytest.raises(FileNotFoundError, match="no policy at /no/such/file.pt: no such file"):
        resolve("learned=/no/such/file.pt", **PRESET)


def test_a_scenario_controller_adds_no_tuned_gains():
    scn = fvsa_env.Scenario.load(SCENARIOS / "fig3_one_obstacle.toml")
    assert resolve("analytic", scenario=scn).env_kwargs == {}
    assert resolve("no-avoid", scenario=scn).env_kwargs == {"avoid": "none"}


def test_simulate_with_the_analytic_controller_is_the_analytic_rollout():
    path = SCENARIOS / "fig4_two_distant_obstacles.toml"
    a = fvsa_env.simulate(path)
    b = fvsa_env.simulate(path, controller="analytic")
    n = len(b.t)
    assert 1 < n <= len(a.t)
    np.testing.assert_array_equal(b.positions, a.positions[:n])
    np.testing.assert_array_equal(b.velocities, a.velocities[:n])
    assert b.substeps == int(np.sum(a.substeps_per_step[: n - 1]))


def test_simulate_with_the_shipped_policy_on_a_scenario_file():
    path = SCENARIOS / "fig4_two_distant_obstacles.toml"
    r = fvsa_env.simulate(path, controller="learned")
    assert r.extra["controller"] == "learned"
    assert r.metrics["final_goal_error"] < 0.05  # the episode ended at the goal
    assert r.metrics["obstacle_contacts"] == 0
    assert np.all(np.isnan(r.controls))


def test_cli_simulate_takes_a_controller(tmp_path):
    path = SCENARIOS / "fig4_two_distant_obstacles.toml"
    r = run_cli("simulate", "--controller", "learned", path, "--json", tmp_path / "m.json")
    assert r.returncode == 0, r.stderr
    assert "controller planner student (student-waypoint)" in r.stdout
    doc = json.loads((tmp_path / "m.json").read_text())
    assert doc["metrics"]["final_goal_error"] < 0.05
    r = run_cli("simulate", "--controller", "bogus", path)
    assert r.returncode == 2 and r.stderr.startswith("error: unknown controller 'bogus'")


def test_the_shipped_example_controller_and_scenarios_by_name(tmp_path, monkeypatch):
    # from any directory: the package's example controller and scenarios, by name
    monkeypatch.chdir(tmp_path)
    spec = "fvsa_env.examples.my_controller:same_turn"
    c = resolve(spec, **PRESET)
    assert c.name == spec
    r = fvsa_env.simulate("fig4", controller=spec)
    ref = fvsa_env.simulate(SCENARIOS / "fig4_two_distant_obstacles.toml", controller=spec)
    np.testing.assert_array_equal(r.positions, ref.positions)
    # the same module as examples/my_controller.py in a clone (a link to it)
    from fvsa_env.examples import my_controller

    link = SCENARIOS.parents[1] / "examples" / "my_controller.py"
    assert link.is_symlink() and link.resolve() == Path(my_controller.__file__).resolve()


def test_evaluate_on_scenario_files(tmp_path):
    files = [SCENARIOS / "fig4_two_distant_obstacles.toml", SCENARIOS / "fig3_one_obstacle.toml"]
    r = evaluate(["analytic", "learned"], scenarios=files, progress=False)
    assert r["config"]["scenarios"] == [str(f) for f in files]
    assert r["controllers"]["learned"]["episodes"] == 2
    names = [e["scenario"] for e in r["episodes"] if e["controller"] == "learned"]
    assert names == [str(f) for f in files]
    # the same episode as the controller's own rollout of the file
    roll = fvsa_env.simulate(files[0], controller="learned")
    rec = next(e for e in r["episodes"] if e["controller"] == "learned")
    assert rec["steps"] == len(roll.t) - 1
    assert rec["path_length"] == pytest.approx(roll.metrics["path_length"], rel=1e-12)
    out = tmp_path / "r.json"
    res = run_cli("evaluate", "--controllers", "analytic,mine=learned", "--scenario", *files,
                  "--no-progress", "--json", out)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert set(json.loads(out.read_text())["controllers"]) == {"analytic", "mine"}


def test_evaluate_field_parameters_from_the_command_line(tmp_path):
    field = {"preset": "dense", "n_obstacles": 3}
    out = tmp_path / "r.json"
    res = run_cli("evaluate", "--controllers", "analytic", "--episodes", "2", "--field",
                  json.dumps(field), "--no-progress", "--json", out)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert json.loads(out.read_text())["config"]["field"] == field
    scn = fvsa_env.Scenario.random(2_000_000, field=field)
    assert len(scn.obstacles) == 3
    res = run_cli("evaluate", "--field", "{not json", "--no-progress")
    assert res.returncode == 2 and "not a JSON object" in res.stderr


def test_evaluate_help_lists_every_controller_on_one_line():
    r = run_cli("evaluate", "--help")
    lines = r.stdout.splitlines()
    for name in CONTROLLERS:
        assert sum(ln.strip().startswith(name + " ") for ln in lines) == 1, name
    (old,) = [ln for ln in lines if ln.strip().startswith("learned-pentagon ")]
    assert "the old name of ppo-dnu-pentagon" in old


@pytest.mark.parametrize("name", ["learned", "planner"])
def test_controlled_env_plays_the_benchmarks_episode(name):
    env = ControlledEnv(name, formation="ring", field="dense", max_episode_steps=600)
    obs, _ = env.reset(seed=2_000_001)
    steps, info, done = 0, {}, False
    while not done:
        obs, _r, term, trunc, info = env.step(env.controller_action())
        steps += 1
        done = term or trunc
    rec = run_episodes(resolve(name, "ring", "dense"), [2_000_001],
                       {"formation": "ring", "field": "dense"}, num_envs=1)[0]  # fmt: skip
    assert steps == rec["steps"] and bool(info["is_success"]) == rec["success"]


def test_observation_layout_is_the_engines():
    layout = _core.OBS_LAYOUT
    assert observation.BASE == layout["base"] and observation.PER_OBSTACLE == layout["per_obstacle"]
    for name, (offset, width) in layout["slot"].items():
        assert observation.slot_feature(name) == slice(offset, offset + width)
    env = fvsa_env.envs.FVSAEnv(formation="grid", field="medium")
    obs, _ = env.reset(seed=3)
    slots = observation.slots(obs[None], 4)[0]
    active = slots[:, observation.slot_index("active")]
    assert np.all(active == (np.asarray(env.slot_agents) >= 0))
    nu = slots[:, observation.slot_feature("nu")][:, 0] * observation.SCALES["nu"]
    agents = np.asarray(env.slot_agents)
    np.testing.assert_allclose(np.sinh(nu), np.asarray(env.nu)[agents], rtol=1e-5, atol=1e-6)
    assert observation.per_slot(4) == env.obs_per_slot


def test_the_planners_waypoint_moves_by_the_envs_dt():
    scn = fvsa_env.Scenario.load(SCENARIOS / "fig3_one_obstacle.toml").replace(sim={"dt": 0.1})
    assert resolve("planner", scenario=scn).dt == 0.1
    assert resolve("planner", **PRESET).dt == _core.env_defaults()["dt"]
    env = ControlledEnv("planner", formation="pentagon", field="medium", dt=0.025)
    assert env.controller.dt == 0.025
