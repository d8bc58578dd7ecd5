"""The benchmark: controllers, pairing, statistics, JSON/CSV schema, CLI."""

import csv
import json
import math

import numpy as np
import pytest

from fvsa_env import benchmark as ev
from fvsa_env.__main__ import main
from tests.helpers.common import OBS_PER_SLOT, obs_shape, run_cli

KW = dict(field="sparse", formation="pentagon", num_envs=8, progress=False)


@pytest.fixture(scope="module")
def report():
    return ev.evaluate(
        ["analytic", "no-avoid", "analytic-paper"], episodes=12, seed=2_000_000, **KW
    )


def test_schema_and_pairing(report):
    assert set(report) >= {"config", "controllers", "paired", "episodes"}
    for name, r in report["controllers"].items():
        for key in (
            "episodes",
            "success_rate",
            "success_ci",
            "obstacle_collision_rate",
            "agent_collision_rate",
            "min_obstacle_clearance_median",
            "time_to_converge_median",
            "control_effort_mean",
            "formation_error_mean",
        ):
            assert key in r, (name, key)
        assert r["episodes"] == 12
        lo, hi = r["success_ci"]
        assert 0.0 <= lo <= r["success_rate"] <= hi <= 1.0
    seeds = {
        n: [e["seed"] for e in report["episodes"] if e["controller"] == n]
        for n in report["controllers"]
    }
    assert all(s == list(range(2_000_000, 2_000_012)) for s in seeds.values())
    assert len(report["paired"]) == 3
    for p in report["paired"]:
        assert 0.0 <= p["p_value"] <= 1.0
        assert p["episodes"] == 12


def test_success_means_no_contact_and_converged(report):
    wins = [e for e in report["episodes"] if e["success"]]
    # the seeded fields give the tuned law successes (and the no-avoid ablation contacts),
    # so the implication below is checked on real episodes
    assert any(e["controller"] == "analytic" for e in wins)
    assert len(wins) < len(report["episodes"])
    for e in wins:
        assert not e["obstacle_collision"]
        assert e["min_obstacle_clearance"] > 0
        assert e["time_to_converge"] is not None


def test_safe_reached_and_converged_make_up_success(report):
    eps = report["episodes"]
    for e in eps:
        # success is safe and converged; converging ends within the tolerance: reached
        assert e["success"] == (e["safe"] and e["converged"]), e
        assert e["safe"] == (not e["obstacle_collision"])
        assert not e["converged"] or e["reached"]
        assert e["reached"] == (e["final_goal_error"] < 0.05)
    # the fields tell them apart: the no-avoid ablation converges through obstacles (not
    # safe), and some episodes are safe without success
    assert any(e["converged"] and not e["safe"] for e in eps)
    assert any(not e["success"] for e in eps) and any(e["success"] for e in eps)
    for name, r in report["controllers"].items():
        mine = [e for e in eps if e["controller"] == name]
        for key in ("safe", "reached", "converged"):
            assert r[f"{key}_rate"] == pytest.approx(np.mean([e[key] for e in mine]))
            lo, hi = r[f"{key}_ci"]
            assert 0.0 <= lo <= r[f"{key}_rate"] <= hi <= 1.0
    table = ev.format_report(report)
    head = table.splitlines()[2]
    assert "success [95% CI]" in head and " safe " in head and " reached " in head


def test_paired_counts_match_records(report):
    by = {
        n: {e["seed"]: e["success"] for e in report["episodes"] if e["controller"] == n}
        for n in report["controllers"]
    }
    for p in report["paired"]:
        a, b = by[p["a"]], by[p["b"]]
        assert p["only_a_succeeds"] == sum(a[s] and not b[s] for s in a)
        assert p["only_b_succeeds"] == sum(b[s] and not a[s] for s in a)


def test_deterministic_for_a_seed(report):
    again = ev.evaluate(
        ["analytic", "no-avoid", "analytic-paper"], episodes=12, seed=2_000_000, **KW
    )
    assert again["episodes"] == report["episodes"]


def test_wave_size_does_not_change_results(report):
    r = ev.evaluate(
        ["analytic"], episodes=12, seed=2_000_000, field="sparse", num_envs=5, progress=False
    )
    mine = [e for e in report["episodes"] if e["controller"] == "analytic"]
    assert r["episodes"] == mine


def test_episode_equals_simulate_of_the_field():
    """Field k of the benchmark is Scenario.random(k): the analytic episode is its simulation."""
    import fvsa_env

    rec = ev.evaluate(["analytic"], episodes=1, seed=2_000_003, **KW)["episodes"][0]
    gains = ev.tuned_gains("pentagon", "sparse")
    scn = fvsa_env.Scenario.random(
        2_000_003, formation="pentagon", field="sparse", controller=gains
    )
    r = fvsa_env.simulate(scn, duration=rec["steps"] * scn.dt)
    assert math.isclose(
        r.metrics["min_obstacle_clearance"], rec["min_obstacle_clearance"], rel_tol=0, abs_tol=1e-12
    )
    assert math.isclose(r.metrics["control_effort"], rec["control_effort"], rel_tol=1e-12)


def test_user_controller_zero_equals_analytic(report):
    r = ev.evaluate(
        ["tests.helpers.controllers:zero", "tests.helpers.controllers:push"],
        episodes=12,
        seed=2_000_000,
        **KW,
    )
    zero = [
        {**e, "controller": "analytic"} for e in r["episodes"] if e["controller"].endswith(":zero")
    ]
    mine = [e for e in report["episodes"] if e["controller"] == "analytic"]
    assert zero == mine
    push = [e for e in r["episodes"] if e["controller"].endswith(":push")]
    assert [e["min_obstacle_clearance"] for e in push] != [
        e["min_obstacle_clearance"] for e in mine
    ]


def test_overrides_and_bad_names():
    c = ev.resolve('analytic[nu_gain=40;avoid="all"]', "pentagon", "medium")
    assert c.env_kwargs["nu_gain"] == 40 and c.env_kwargs["avoid"] == "all"
    assert ev.split_controllers("analytic,analytic[nu_gain=1;b=2],no-avoid") == [
        "analytic",
        "analytic[nu_gain=1;b=2]",
        "no-avoid",
    ]
    with pytest.raises(ValueError, match="unknown controller"):
        ev.resolve("bogus", "pentagon", "medium")
    with pytest.raises(FileNotFoundError, match="no policy at .*: no such file"):
        ev.resolve("learned=/nonexistent/model.zip", "pentagon", "medium")
    with pytest.raises(ValueError, match="listed twice"):
        ev.evaluate(["analytic", "analytic"], episodes=2, **KW)


def test_learned_checkpoint_roundtrip(tmp_path):
    """learned=PATH loads any SB3 checkpoint (algorithm read from the zip) with its sidecar."""
    from stable_baselines3 import PPO

    from fvsa_env.sb3 import SB3VecEnv

    venv = SB3VecEnv(2, field="sparse", seed=0)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    path = tmp_path / "tiny.zip"
    model.save(path)
    (tmp_path / "tiny.json").write_text(
        json.dumps({"env_kwargs": {"residual_scale": 3.0}, "shared": False})
    )
    c = ev.resolve(f"learned={path}", "pentagon", "sparse")
    assert c.env_kwargs["residual_scale"] == 3.0 and c.policy is not None
    r = ev.evaluate([f"learned={path}"], episodes=2, seed=2_000_000, **KW)
    assert r["controllers"][f"learned={path}"]["episodes"] == 2


def test_shipped_policy_loads():
    if not ev.SHIPPED_PPO_DNU_PENTAGON.exists():
        pytest.fail(f"the shipped policy {ev.SHIPPED_PPO_DNU_PENTAGON} is missing")
    c = ev.resolve("ppo-dnu-pentagon", "pentagon", "medium")
    (width,) = obs_shape(formation="pentagon", field="medium")
    shape = (3, width) if not c.shared else (3 * width // OBS_PER_SLOT, OBS_PER_SLOT)
    obs = np.zeros(shape, dtype=np.float32)
    a = c.policy(obs)
    assert np.all(np.abs(a) <= 1.0)


def test_json_csv_plots_and_cli(tmp_path, report):
    ev.write_json(report, tmp_path / "r.json")
    doc = json.loads((tmp_path / "r.json").read_text())
    assert set(doc) == {"config", "controllers", "paired"}
    ev.write_csv(report, tmp_path / "e.csv")
    rows = list(csv.DictReader(open(tmp_path / "e.csv")))
    assert len(rows) == 36 and {"controller", "seed", "success"} <= set(rows[0])
    assert {"safe", "reached", "converged"} <= set(rows[0])
    from fvsa_env.benchmark.episodes import parse_record

    assert parse_record(rows[0])["safe"] in (True, False)
    files = ev.make_plots(report, tmp_path / "plots", n_fields=2)
    assert all(f.exists() and f.stat().st_size > 1000 for f in files)
    code = main(
        [
            "evaluate",
            "--controllers",
            "analytic,no-avoid",
            "--episodes",
            "4",
            "--field",
            "sparse",
            "--num-envs",
            "4",
            "--no-progress",
            "--json",
            str(tmp_path / "cli.json"),
        ]
    )
    assert code == 0
    doc = json.loads((tmp_path / "cli.json").read_text())
    assert doc["controllers"]["analytic"]["episodes"] == 4
    assert main(["evaluate", "--controllers", "bogus", "--episodes", "2", "--no-progress"]) == 2


def test_cli_module_entry_point():
    r = run_cli("evaluate", "--help")
    assert r.returncode == 0 and "--controllers" in r.stdout


@pytest.mark.slow
def test_shipped_specialist_beats_the_tuned_analytic_law_on_validation_fields():
    """A regression test of the shipped pentagon specialist, on 48 validation fields (never
    the evaluation seeds): the learned residual must win clearly and paired."""
    r = ev.evaluate(
        ["analytic", "ppo-dnu-pentagon"],
        episodes=48,
        seed=ev.VALIDATION_SEEDS[0] + 500,
        field="medium",
        formation="pentagon",
        num_envs=48,
        progress=False,
    )
    a = r["controllers"]["analytic"]
    b = r["controllers"]["ppo-dnu-pentagon"]
    assert b["success_rate"] >= a["success_rate"] + 0.2, (a["success_rate"], b["success_rate"])
    assert b["obstacle_collision_rate"] < a["obstacle_collision_rate"]
    assert b["agent_collision_rate"] <= a["agent_collision_rate"]
    (p,) = r["paired"]
    assert p["p_value"] < 0.05


def test_preset_rates_are_the_episodes_rates_of_each_preset():
    c = ev.resolve("analytic", "random", "gap")
    rows = ev.preset_rates(c, ["pentagon/sparse", "random/gap/n5"], 3)
    assert [r["preset"] for r in rows] == ["pentagon/sparse", "random/gap/n5"]
    recs = ev.run_episodes(
        c, range(ev.VALIDATION_SEEDS[0], ev.VALIDATION_SEEDS[0] + 3),
        {"formation": "random", "field": "gap", "n_agents": 5},
    )  # fmt: skip
    for key in ("success", "obstacle_collision", "interior_collision", "agent_collision"):
        assert rows[1][f"{key}_rate"] == np.mean([r[key] for r in recs])
