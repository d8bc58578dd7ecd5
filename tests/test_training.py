"""The training loops of the package (``fvsa_env.training``): their pieces, and each loop
end to end on a tiny budget, its checkpoint run as a controller."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
pytest.importorskip("scipy")

from fvsa_env.benchmark import run_episodes  # noqa: E402
from fvsa_env.controllers import resolve, student  # noqa: E402
from fvsa_env.training import dagger  # noqa: E402

PRESET = {"formation": "pentagon", "field": "medium"}


def test_training_presets_cover_every_formation_and_field():
    presets = dagger.training_presets()
    kinds = {(p["formation"], p["field"]) for p in presets}
    assert {(f, fl) for f in dagger.FORMATIONS for fl in dagger.FIELDS} <= kinds
    sizes = {p["n_agents"] for p in presets if p["formation"] == "random"}
    assert sizes == set(dagger.RANDOM_SIZES)


def test_dagger_collects_expert_labels_and_fits_them():
    rng = np.random.default_rng(0)
    seeds = range(2**62, 2**62 + 2)
    x, y, ok = dagger.collect(PRESET, seeds, None, 4, 4, 0.0, rng)
    assert x.shape[0] == y.shape[0] > 50 and x.shape[1:] == (5, 32) and y.shape[1:] == (5, 4)
    assert ok.all()  # the noiseless expert reaches the goal
    # the labels are the expert's: its residual rebuilt from them drives as the expert does
    torch.manual_seed(0)
    torch.set_num_threads(1)
    net = student.WaypointNet(4, 16)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    data = {x.shape[1]: [x, y]}
    first = dagger.fit(net, opt, data, 4, 32, rng)
    later = dagger.fit(net, opt, data, 60, 32, rng)
    assert later < 0.5 * first, (first, later)


@pytest.mark.slow
def test_dagger_end_to_end_writes_a_student_that_every_entry_point_runs(tmp_path):
    code = dagger.main(
        ["--iterations", "0", "--episodes", "1", "--updates", "20", "--hidden", "16",
         "--val-episodes", "2", "--val-presets", "pentagon/medium", "--out", str(tmp_path)]
    )  # fmt: skip
    assert code == 0
    meta = json.loads((tmp_path / "best.json").read_text())
    assert meta["format"] == student.CHECKPOINT_FORMAT and len(meta["curve"]) == 1
    c = resolve(f"learned={tmp_path / 'best.pt'}", **PRESET)
    assert "student-waypoint" in c.description
    assert len(run_episodes(c, range(2_000_000, 2_000_002), PRESET)) == 2


def test_collect_plays_under_a_condition():
    rng = np.random.default_rng(0)
    seeds = range(2**62, 2**62 + 2)
    clean = dagger.collect(PRESET, seeds, None, 4, 4, 0.0, rng)
    rng = np.random.default_rng(0)
    noisy = dagger.collect(PRESET, seeds, None, 4, 4, 0.0, rng, dagger.condition_kwargs("noisy"))
    assert clean[0].shape[1:] == noisy[0].shape[1:]
    # the same fields, but the observation is noisy: the student's inputs differ
    n = min(len(clean[0]), len(noisy[0]))
    assert not np.array_equal(clean[0][:n], noisy[0][:n])
    rng = np.random.default_rng(0)
    again = dagger.collect(PRESET, seeds, None, 4, 4, 0.0, rng, dagger.condition_kwargs("clean"))
    assert np.array_equal(clean[0], again[0]) and np.array_equal(clean[1], again[1])


def _validation(**means):
    return {n: {"mean_success_rate": m, "presets": []} for n, m in means.items()}


def test_ship_rule_needs_better_on_the_mix_and_at_most_the_tolerance_lost_on_the_first():
    base = _validation(clean=0.95, realistic=0.50)
    ok, why = dagger.ship_rule(_validation(clean=0.94, realistic=0.60), base, 0.02)
    assert ok and "better" in why and "within" in why
    ok, why = dagger.ship_rule(_validation(clean=0.92, realistic=0.60), base, 0.02)
    assert not ok and "beyond" in why  # 3 points lost on clean
    ok, why = dagger.ship_rule(_validation(clean=0.99, realistic=0.50), base, 0.02)
    assert not ok and "not better" in why  # equal is not better
    with pytest.raises(ValueError, match="a condition besides the first"):
        dagger.ship_rule(_validation(clean=1.0), _validation(clean=0.5), 0.02)


@pytest.mark.slow
def test_dagger_with_a_condition_mix_from_a_student_applies_the_ship_rule(tmp_path):
    init = tmp_path / "init.pt"
    torch.manual_seed(0)
    student.save(student.WaypointNet(4, 16), init)
    out = tmp_path / "run"
    code = dagger.main(
        ["--iterations", "0", "--episodes", "1", "--updates", "5", "--val-episodes", "1",
         "--val-presets", "pentagon/medium", "--conditions", "clean,noisy", "--init", str(init),
         "--baseline", str(init), "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    meta = json.loads((out / "best.json").read_text())
    assert meta["conditions"] == ["clean", "noisy"] and meta["hidden"] == 16
    assert set(meta["curve"][0]["conditions"]) == {"clean", "noisy"}
    assert set(meta["baseline_validation"]) == {"clean", "noisy"}
    assert isinstance(meta["ship_rule"]["holds"], bool) and meta["ship_rule"]["reason"]


@pytest.mark.slow
def test_ppo_dnu_end_to_end(tmp_path):
    from fvsa_env.training import ppo_dnu

    code = ppo_dnu.main(
        ["--timesteps", "512", "--envs-per-preset", "1", "--n-steps", "8", "--batch-size", "64",
         "--epochs", "1", "--hidden", "16", "--eval-every", "10000000", "--val-episodes", "2",
         "--val-presets", "pentagon/medium", "--out", str(tmp_path)]
    )  # fmt: skip
    assert code == 0
    meta = json.loads((tmp_path / "best.json").read_text())
    assert meta["timesteps_run"] >= 512 and meta["curve"][0]["timesteps"] == 0
    c = resolve(f"ppo-dnu={tmp_path / 'best.zip'}", "ring", "gap")
    assert len(run_episodes(c, range(2_000_000, 2_000_002), {"formation": "ring", "field": "gap"}))


@pytest.mark.slow
def test_residual_end_to_end(tmp_path):
    from fvsa_env.training import residual

    code = residual.main(
        ["--timesteps", "512", "--num-envs", "4", "--eval-every", "10000000",
         "--val-episodes", "2", "--no-progress", "--out", str(tmp_path)]
    )  # fmt: skip
    assert code == 0
    meta = json.loads((tmp_path / "best.json").read_text())
    assert meta["algo"] == "ppo" and meta["baseline_validation_success_rate"] is not None
    c = resolve(f"sb3={tmp_path / 'best.zip'}", **PRESET)
    assert c.obs_shape == (160,)
    assert len(run_episodes(c, range(2_000_000, 2_000_002), PRESET)) == 2
