"""SB3 helpers (zero-initialised residual models, episode statistics), self-describing
checkpoints, and evaluate's checks that a controller fits the formation before it runs."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import VecNormalize

from fvsa_env import benchmark as ev
from fvsa_env.__main__ import main
from fvsa_env.sb3 import (
    SB3VecEnv,
    load_checkpoint,
    read_sidecar,
    residual_model,
    save_checkpoint,
)
from tests.helpers.common import OBS_PER_SLOT, SCENARIOS, obs_shape

KW = {"field": "sparse", "formation": "pentagon", "num_envs": 4, "progress": False}


# ---------------------------------------------------------------------------------------
# residual models and episode statistics
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("shared", [False, True])
def test_residual_model_starts_at_the_analytic_law(algo, shared):
    venv = SB3VecEnv(2, shared=shared, field="sparse", seed=0)
    model = residual_model(algo, venv, seed=0, **({"learning_starts": 0} if algo == "sac" else {}))
    assert isinstance(model, PPO if algo == "ppo" else SAC)
    obs = venv.reset()
    rng = np.random.default_rng(0)
    for batch in (obs, rng.uniform(-3, 3, obs.shape).astype(np.float32)):
        act, _ = model.predict(batch, deterministic=True)
        assert np.array_equal(act, np.zeros_like(act)), "mean residual exactly 0"
    # so the first policy plays exactly the analytic law, field for field
    c = ev.Controller("step0", {}, lambda o: model.predict(o, deterministic=True)[0], shared)
    base = {"formation": "pentagon", "field": "sparse"}
    learned = ev.run_episodes(c, range(2_000_000, 2_000_004), base, 4, max_episode_steps=120)
    analytic = ev.run_episodes(
        ev.Controller("step0"), range(2_000_000, 2_000_004), base, 4, max_episode_steps=120
    )
    for a, b in zip(learned, analytic, strict=True):
        assert {k: v for k, v in a.items() if k != "controller"} == {
            k: v for k, v in b.items() if k != "controller"
        }


def test_residual_model_rejects_other_algorithms():
    with pytest.raises(ValueError, match="algo"):
        residual_model("dqn", SB3VecEnv(1, field="sparse"))


@pytest.mark.parametrize("shared", [False, True])
def test_vecenv_reports_episode_returns_and_lengths(shared):
    T = 7
    venv = SB3VecEnv(2, shared=shared, field="sparse", max_episode_steps=T, seed=0)
    venv.reset()
    rows = venv.num_envs
    ret = np.zeros(rows)
    episodes = []
    rng = np.random.default_rng(0)
    for _ in range(3 * T):
        a = rng.uniform(-1, 1, (rows, *venv.action_space.shape)).astype(np.float32)
        _, rew, done, infos = venv.step(a)
        ret += rew
        for i in np.flatnonzero(done):
            ep = infos[i].get("episode")
            if shared and i % venv.slots != 0:
                assert ep is None, "one episode record per environment, on its first row"
                ret[i] = 0.0
                continue
            assert ep["l"] == T and ep["r"] == pytest.approx(ret[i], rel=1e-5, abs=1e-5)
            episodes.append(ep)
            ret[i] = 0.0
    assert len(episodes) == 2 * 3


def test_sb3_logs_ep_rew_mean_without_vecmonitor(tmp_path):
    from stable_baselines3.common.logger import configure

    venv = SB3VecEnv(2, field="sparse", max_episode_steps=8, seed=0)
    model = residual_model("ppo", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(32)
    lines = (tmp_path / "progress.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert "rollout/ep_rew_mean" in header and "rollout/ep_len_mean" in header
    row = dict(zip(header, lines[1].split(","), strict=True))
    assert float(row["rollout/ep_len_mean"]) == 8.0
    assert np.isfinite(float(row["rollout/ep_rew_mean"]))


# ---------------------------------------------------------------------------------------
# self-describing checkpoints
# ---------------------------------------------------------------------------------------
def _normalized_ppo(formation="pentagon", shared=False, **kw):
    venv = VecNormalize(
        SB3VecEnv(2, shared=shared, field="sparse", formation=formation, seed=0, **kw),
        norm_reward=False,
    )
    model = residual_model("ppo", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0)
    model.learn(64)  # moves the action head off zero and the normalization statistics
    return model, venv


def test_checkpoint_keeps_what_evaluate_needs(tmp_path):
    model, venv = _normalized_ppo(residual_scale=4.0, terminate_on_collision=True)
    path = save_checkpoint(model, tmp_path / "run" / "best", note="tiny")
    assert path == tmp_path / "run" / "best.zip" and path.exists()
    meta = read_sidecar(path)
    assert meta["algo"] == "ppo" and meta["shared"] is False and meta["note"] == "tiny"
    assert meta["env_kwargs"]["formation"] == "pentagon"
    assert meta["env_kwargs"]["residual_scale"] == 4.0
    assert {"nu_gain", "alpha", "b"} <= set(meta["env_kwargs"]), "the analytic law it trained on"
    assert "terminate_on_collision" not in meta["env_kwargs"], "training-only keywords stay out"
    assert meta["train_kwargs"]["terminate_on_collision"] is True
    assert meta["observation_shape"] == list(obs_shape(formation="pentagon"))
    assert meta["action_shape"] == [5]
    vn = meta["vecnormalize"]
    np.testing.assert_allclose(vn["mean"], venv.obs_rms.mean)
    np.testing.assert_allclose(vn["var"], venv.obs_rms.var)

    # evaluate's policy applies the statistics to raw observations, as VecNormalize does
    c = ev.resolve(f"learned={path}", "pentagon", "sparse")
    assert c.env_kwargs["residual_scale"] == 4.0 and not c.shared
    raw = venv.get_original_obs()
    want, _ = model.predict(venv.normalize_obs(raw), deterministic=True)
    np.testing.assert_allclose(c.policy(raw), want, rtol=1e-5, atol=1e-6)
    loaded, meta2 = load_checkpoint(path)
    assert isinstance(loaded, PPO) and meta2 == meta
    r = ev.evaluate([f"learned={path}"], episodes=2, **KW)
    assert r["controllers"][f"learned={path}"]["episodes"] == 2


def test_checkpoint_of_a_dummy_vec_env_of_gym_envs(tmp_path):
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(lambda: gym.make("FVSA-v0", field="sparse", formation="wedge"), 2)
    model = residual_model("ppo", venv, n_steps=16, batch_size=32, seed=0)
    meta = read_sidecar(save_checkpoint(model, tmp_path / "gym.zip"))
    assert meta["shared"] is False and meta["env_kwargs"]["formation"] == "wedge"
    with pytest.raises(TypeError, match="SB3VecEnv"):
        save_checkpoint(model, tmp_path / "x.zip", env=object())


def test_shared_checkpoint_needs_no_hand_written_sidecar(tmp_path):
    venv = SB3VecEnv(2, shared=True, field="sparse", seed=0)
    model = residual_model("ppo", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0)
    path = save_checkpoint(model, tmp_path / "shared.zip")
    assert read_sidecar(path)["shared"] is True
    r = ev.evaluate([f"learned={path}"], episodes=2, **KW)
    assert r["controllers"][f"learned={path}"]["episodes"] == 2
    # a bare SB3 zip (no sidecar): the per-co-leader observation shape tells it is shared
    bare = tmp_path / "bare.zip"
    model.save(bare)
    c = ev.resolve(f"learned={bare}", "pentagon", "sparse")
    ev.check_controller(c, {"formation": "pentagon", "field": "sparse"})
    assert c.shared


def test_mismatched_formation_fails_before_anything_runs(tmp_path):
    model = residual_model("ppo", SB3VecEnv(1, field="sparse", formation="ring", seed=0))
    path = save_checkpoint(model, tmp_path / "ring.zip")
    name = f"learned={path}"
    ring, pentagon = obs_shape(formation="ring"), obs_shape(formation="pentagon")
    with pytest.raises(
        ValueError,
        match=rf"controller learned=.*ring.*{re.escape(str(ring))}.*{re.escape(str(pentagon))}",
    ):
        ev.evaluate(["analytic", name], episodes=2, **KW)
    ok = ev.evaluate([name], episodes=2, **{**KW, "formation": "ring"})
    assert ok["controllers"][name]["episodes"] == 2
    # same observation size, other shape: still an error (the sidecar names the formation)
    wedge = residual_model("ppo", SB3VecEnv(1, field="sparse", formation="wedge", seed=0))
    wpath = save_checkpoint(wedge, tmp_path / "wedge.zip")
    with pytest.raises(ValueError, match="trained on formation 'wedge'"):
        ev.evaluate([f"learned={wpath}"], episodes=2, **KW)


def test_mismatch_messages_name_the_property_and_the_fix(tmp_path):
    def ckpt(name, **kw):
        venv = SB3VecEnv(1, field="sparse", seed=0, **kw)
        return save_checkpoint(residual_model("ppo", venv), tmp_path / f"{name}.zip")

    ring, ring7 = ckpt("ring", formation="ring"), ckpt("ring7", formation="ring", n_agents=7)
    wedge = ckpt("wedge", formation="wedge")
    cases = [
        # (checkpoint, run, what must be said)
        (ring, {"formation": "ring", "n_agents": 7},
         ["the agent count differs (8 agents against 7)",
          "run it with no --n-agents (the preset's default, 8 agents)"]),
        (ring7, {"formation": "ring"},
         ["the agent count differs (7 agents against 8)", "run it with --n-agents 7,"]),
        (ring7, {"formation": "ring", "n_agents": 10},
         ["(7 agents against 10)", "run it with --n-agents 7,"]),
        (ring7, {},
         ["the formation differs ('ring' against 'pentagon')",
          "run it with --formation ring --n-agents 7,"]),
        (ring, {},
         ["the formation differs ('ring' against 'pentagon')", "run it with --formation ring,"]),
        (wedge, {},
         ["the formation differs ('wedge' against 'pentagon') (the same observation shape, "
          "but other agents in its slots)", "run it with --formation wedge,"]),
    ]  # fmt: skip
    for path, run, said in cases:
        with pytest.raises(ValueError) as e:
            ev.evaluate([f"learned={path}"], episodes=2, **{**KW, **run})
        msg = str(e.value)
        assert msg.startswith(f"controller learned={path}: "), msg
        for text in said:
            assert text in msg, (run, msg)
        # never the old contradiction: both shapes the same, given as the difference
        assert "takes observations of shape" not in msg, msg
    # a bare zip (no sidecar) tells its co-leader slots by its observation shape alone; the
    # fix names the options that give a formation that many co-leaders
    bare = tmp_path / "bare.zip"
    shutil.copy(ring, bare)
    with pytest.raises(ValueError) as e:
        ev.evaluate([f"learned={bare}"], episodes=2, **KW)
    msg = str(e.value)
    assert "the co-leader slots differ (6 against 5)" in msg, msg
    assert "run it with --formation ring" in msg and "a checkpoint trained with 5" in msg, msg
    # on a scenario file the fix is a scenario (there is no --formation to give)
    from fvsa_env.controllers.rollout import simulate

    with pytest.raises(ValueError) as e:
        simulate(SCENARIOS / "fig3_one_obstacle.toml", f"learned={ring}")
    msg = str(e.value)
    assert "the co-leader slots differ (6 against" in msg, msg
    assert "trained on formation 'ring' with 8 agents" in msg and "a scenario with 6" in msg
    # a different field is no error, but it is said
    with pytest.warns(UserWarning, match=r"trained on field 'sparse', run on field 'dense'"):
        ev.evaluate([f"learned={ring7}"], episodes=2, **{**KW, "formation": "ring",
                                                          "n_agents": 7, "field": "dense"})  # fmt: skip


@pytest.mark.parametrize("shared", [False, True], ids=["central", "shared"])
def test_an_observation_width_mismatch_names_k_obstacles(tmp_path, shared):
    venv = SB3VecEnv(1, field="sparse", seed=0, k_obstacles=2, shared=shared)
    path = save_checkpoint(residual_model("ppo", venv), tmp_path / "k2.zip")
    base = {"formation": "pentagon", "field": "sparse"}
    ev.check_controller(ev.resolve(f"learned={path}", "pentagon", "sparse"), base)  # sidecar
    bare = tmp_path / "bare.zip"
    shutil.copy(path, bare)
    with pytest.raises(ValueError) as e:
        ev.check_controller(ev.resolve(f"learned={bare}", "pentagon", "sparse"), base)
    msg = str(e.value)
    assert "the observation width differs" in msg, msg
    fix = f"learned={bare}[k_obstacles=2]"
    assert f"trained with k_obstacles 2 (this run has 4): run it as {fix}," in msg, msg
    ev.check_controller(ev.resolve(fix, "pentagon", "sparse"), base)  # the fix fits


def test_the_field_note_is_a_cli_warning_line(tmp_path, capsys):
    venv = SB3VecEnv(1, field="sparse", seed=0)
    path = save_checkpoint(residual_model("ppo", venv), tmp_path / "sparse.zip")
    args = ["evaluate", "--controllers", f"learned={path}", "--episodes", "2", "--no-progress"]
    assert main([*args, "--field", "dense"]) == 0
    err = capsys.readouterr().err
    assert f"warning: controller learned={path}: trained on field 'sparse', run on field " in err
    assert main([*args, "--field", "sparse"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_shipped_specialist_on_another_formation_is_a_clear_cli_error(tmp_path, capsys):
    t0 = time.perf_counter()
    code = main(
        [
            "evaluate",
            "--controllers",
            "analytic,all-avoid,ppo-dnu-pentagon",
            "--formation",
            "ring",
            "--episodes",
            "300",
            "--no-progress",
            "--out",
            str(tmp_path / "out"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: controller ppo-dnu-pentagon:")
    assert str(obs_shape(formation="pentagon")) in err and str(obs_shape(formation="ring")) in err
    assert "--formation pentagon" in err
    out = tmp_path / "out"
    assert not out.exists() or not any(out.iterdir()), "nothing written"
    assert time.perf_counter() - t0 < 20, "it failed before running 600 episodes"


# ---------------------------------------------------------------------------------------
# module:callable controllers
# ---------------------------------------------------------------------------------------
def test_wrong_output_shape_names_the_controller_and_the_expected_shape(tmp_path, capsys):
    name = "tests.helpers.bad_controllers:wrong_width"
    with pytest.raises(ValueError) as e:
        ev.evaluate(["analytic", name], episodes=2, **KW)
    msg = str(e.value)
    assert msg.startswith(f"controller {name}: returned actions of shape (2, 3)")
    assert "expected (2, 5)" in msg
    code = main(["evaluate", "--controllers", name, "--episodes", "2", "--no-progress"])
    assert code == 2 and "expected (2, 5)" in capsys.readouterr().err


CONTROLLER = f"""
import numpy as np

def zero(obs):
    return np.zeros((obs.shape[0], obs.shape[1] // {OBS_PER_SLOT}), np.float32)
"""


@pytest.mark.parametrize("how", ["console script", "python -m"])
def test_module_callable_resolves_from_the_current_directory(tmp_path, how):
    (tmp_path / "my_ctl.py").write_text(CONTROLLER)
    script = Path(sys.executable).with_name("fvsa-env")
    assert script.exists(), "the console script is installed with the package"
    cmd = [str(script)] if how == "console script" else [sys.executable, "-m", "fvsa_env"]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    r = subprocess.run(
        [
            *cmd,
            "evaluate",
            "--controllers",
            "my_ctl:zero",
            "--episodes",
            "2",
            "--field",
            "sparse",
            "--num-envs",
            "2",
            "--no-progress",
            "--json",
            "r.json",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["controllers"]["my_ctl:zero"]["episodes"] == 2


# ---------------------------------------------------------------------------------------
# descriptions and untuned presets
# ---------------------------------------------------------------------------------------
def test_descriptions_follow_overrides_and_untuned_presets_say_so():
    r = ev.evaluate(["analytic", "analytic[nu_gain=40]"], episodes=2, **KW)
    d = r["config"]["descriptions"]
    g = ev.tuned_gains("pentagon", "sparse")["nu_gain"]
    assert f"g = {g:g}" in d["analytic"] and "tuned for pentagon/sparse" in d["analytic"]
    assert "g = 40" in d["analytic[nu_gain=40]"] and f"g = {g:g}," not in d["analytic[nu_gain=40]"]
    assert r["config"]["gains_tuned_for_preset"] is True
    assert "untuned" not in ev.format_report(r)
    u = ev.evaluate(["analytic"], episodes=2, **{**KW, "formation": "wedge", "field": "empty"})
    assert u["config"]["gains_tuned_for_preset"] is False
    assert "untuned default" in u["config"]["descriptions"]["analytic"]
    head = ev.format_report(u).splitlines()[:2]
    assert "untuned default" in head[1] and "wedge/empty" in head[1]
