"""Checkpoints load without running code from them: an SB3 zip is rebuilt from its
description and its weights are read as tensors only; its pickles are read as opcodes,
never run. A zip whose pickles refer to anything SB3's own do not (a payload) is refused,
naming the file and ``--trust-checkpoint``; with ``trust=True`` / ``--trust-checkpoint`` it
is unpickled, which says so. The shipped checkpoints and freshly trained ones load this
way and act exactly as SB3's own (pickle) loader makes them act."""

from __future__ import annotations

import base64
import io
import json
import pickle
import shutil
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
import stable_baselines3 as sb3
import torch
from stable_baselines3.common.policies import ActorCriticPolicy

from fvsa_env import benchmark as ev
from fvsa_env.__main__ import main
from fvsa_env.controllers import resolve
from fvsa_env.sb3 import (
    SB3VecEnv,
    UntrustedCheckpoint,
    algorithm_of,
    load_checkpoint,
    pickle_names,
    save_checkpoint,
)
from tests.helpers.common import ROOT, run_cli

FIG3 = ROOT / "examples" / "scenarios" / "fig3_one_obstacle.toml"


class _Payload:
    """Unpickling this writes ``marker``: what a malicious checkpoint's author would run."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


class CustomPolicy(ActorCriticPolicy):
    """A policy class of its own: only its pickle (this module) rebuilds it."""


def _payload(marker: Path) -> str:
    return base64.b64encode(pickle.dumps(_Payload(marker))).decode()


def _rewrite(src: Path, dst: Path, edit, sidecar: bool = True) -> Path:
    """A copy of zip ``src`` at ``dst`` with ``edit(data)`` applied to its JSON data (and
    ``src``'s sidecar next to it when ``sidecar``)."""
    with zipfile.ZipFile(src) as z:
        items = {n: z.read(n) for n in z.namelist()}
    data = json.loads(items["data"])
    edit(data)
    items["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(dst, "w") as z:
        for n, b in items.items():
            z.writestr(n, b)
    if sidecar:
        shutil.copy(src.with_suffix(".json"), dst.with_suffix(".json"))
    return dst


def _evil(tiny: Path, tmp_path: Path, sidecar: bool = True) -> tuple[Path, Path]:
    """A crafted checkpoint: the policy class's pickle is a payload that writes a marker
    (its JSON text still names SB3's policy class). Returns (zip, marker)."""
    marker = tmp_path / "ran"

    def edit(data):
        data["policy_class"][":serialized:"] = _payload(marker)

    return _rewrite(tiny, tmp_path / "evil.zip", edit, sidecar), marker


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A small PPO checkpoint with its sidecar (pentagon, sparse)."""
    d = tmp_path_factory.mktemp("ckpt")
    model = sb3.PPO("MlpPolicy", SB3VecEnv(1, field="sparse", seed=0), device="cpu", seed=0)
    return save_checkpoint(model, d / "tiny.zip")


def _obs(width: int, rows: int = 16) -> np.ndarray:
    return np.random.default_rng(0).uniform(-3, 3, (rows, width)).astype(np.float32)


def _same_actions(a, b, rows: int = 64) -> None:
    """Models ``a`` and ``b`` have the same spaces (bounds included) and act alike."""
    assert a.observation_space == b.observation_space and a.action_space == b.action_space
    obs = _obs(a.observation_space.shape[0], rows)
    want = b.predict(obs, deterministic=True)[0]
    assert np.array_equal(a.predict(obs, deterministic=True)[0], want)
    assert np.abs(want).max() > 0, "the actions compared are not all zero"


def test_the_scanner_reads_names_without_running(tmp_path):
    marker = tmp_path / "ran"
    assert pickle_names(pickle.dumps(_Payload(marker))) == ["builtins.exec"]
    assert not marker.exists()
    assert pickle_names(pickle.dumps(ActorCriticPolicy)) == [
        "stable_baselines3.common.policies.ActorCriticPolicy"
    ]
    with pytest.raises(ValueError, match="does not parse"):
        pickle_names(b"\x80\x05not a pickle")


@pytest.mark.parametrize("sidecar", [True, False], ids=["sidecar", "bare"])
def test_an_evil_zip_does_not_run_and_is_refused_naming_file_and_flag(tiny, tmp_path, sidecar):
    evil, marker = _evil(tiny, tmp_path, sidecar)
    with pytest.raises(UntrustedCheckpoint) as e:
        load_checkpoint(evil)
    msg = str(e.value)
    assert str(evil) in msg and "--trust-checkpoint" in msg and "trust=True" in msg
    assert "'policy_class'" in msg and "builtins.exec" in msg and "nothing in it ran" in msg
    with pytest.raises(UntrustedCheckpoint, match="--trust-checkpoint"):
        resolve(f"learned={evil}", "pentagon", "sparse")
    with pytest.raises(UntrustedCheckpoint, match="--trust-checkpoint"):
        resolve(f"sb3={evil}", "pentagon", "sparse")
    assert not marker.exists(), "loading ran the checkpoint's pickle"
    # trusted, the same file runs its code (the payload is real), and a warning says so
    with pytest.warns(UserWarning, match=r"evil\.zip.*loading it with pickle.*runs any code"):
        with pytest.raises(Exception):  # noqa: B017 - the payload is no policy class
            load_checkpoint(evil, trust=True)
    assert marker.read_text() == "ran"


def test_a_pickle_in_any_entry_is_refused_without_trust(tiny, tmp_path):
    marker = tmp_path / "ran"

    def edit(data):
        data["extra"] = {":type:": "<class 'object'>", ":serialized:": _payload(marker)}

    evil = _rewrite(tiny, tmp_path / "evil.zip", edit)
    with pytest.raises(UntrustedCheckpoint, match=r"'extra'.*builtins\.exec"):
        load_checkpoint(evil)
    assert not marker.exists()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        load_checkpoint(evil, trust=True)
    assert marker.exists()


def test_a_pickle_in_the_weights_is_refused_even_with_trust(tiny, tmp_path):
    marker = tmp_path / "ran"
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(tiny) as z:
        items = {n: z.read(n) for n in z.namelist()}
    buf = io.BytesIO()
    torch.save({"w": _Payload(marker)}, buf)
    items["policy.pth"] = buf.getvalue()
    with zipfile.ZipFile(evil, "w") as z:
        for n, b in items.items():
            z.writestr(n, b)
    with pytest.raises(ValueError, match="tensors"):
        load_checkpoint(evil)
    with pytest.raises(Exception):  # noqa: B017 - torch's own weights_only refusal
        load_checkpoint(evil, trust=True)
    assert not marker.exists()


def test_a_custom_policy_class_needs_trust(tmp_path):
    venv = SB3VecEnv(1, field="sparse", seed=0)
    model = sb3.PPO(CustomPolicy, venv, device="cpu", seed=0, n_steps=16, batch_size=16)
    path = save_checkpoint(model, tmp_path / "custom.zip")
    with pytest.raises(UntrustedCheckpoint, match=r"CustomPolicy.*--trust-checkpoint"):
        load_checkpoint(path)
    with pytest.warns(UserWarning, match="pickle"):
        trusted, _ = load_checkpoint(path, trust=True)
    assert type(trusted.policy) is CustomPolicy


def test_the_cli_runs_no_pickle_unless_told(tiny, tmp_path, capsys):
    evil, marker = _evil(tiny, tmp_path)
    args = ["evaluate", "--controllers", f"learned={evil}", "--field", "sparse"]
    assert main([*args, "--episodes", "2", "--num-envs", "2", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: checkpoint ") and str(evil) in err, err
    assert "--trust-checkpoint" in err
    assert not marker.exists()
    sim = ["simulate", str(FIG3), "--controller", f"learned={evil}", "--quiet"]
    assert main(sim) == 2
    err = capsys.readouterr().err
    assert str(evil) in err and "--trust-checkpoint" in err, err
    assert not marker.exists()
    # with the flag the file's code runs, and the CLI says it loaded it with pickle
    r = run_cli(*args, "--episodes", "2", "--no-progress", "--trust-checkpoint")
    assert marker.exists()
    assert "warning: checkpoint" in r.stderr and "with pickle" in r.stderr, r.stderr
    marker.unlink()
    main([*sim, "--trust-checkpoint"])
    assert marker.exists()
    assert "warning: checkpoint" in capsys.readouterr().err


def test_the_shipped_specialist_loads_without_trust_and_acts_as_sb3_loads_it():
    path = ev.SHIPPED_PPO_DNU_PENTAGON
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning: nothing needs trust
        safe, meta = load_checkpoint(path)
        same, _ = load_checkpoint(path, trust=True)
    assert meta["algo"] == "ppo"
    pickled = algorithm_of(path, "ppo").load(path, device="cpu")  # SB3's pickle path
    _same_actions(safe, pickled, rows=512)
    _same_actions(same, pickled)
    # the benchmark's controller of it: its actions on real observations
    c = resolve("ppo-dnu-pentagon", "pentagon", "medium")
    ev.check_controller(c, {"formation": "pentagon", "field": "medium"})


def test_the_shipped_learned_student_reads_tensors_only(monkeypatch):
    calls: list[dict] = []
    real = torch.load

    def load(*args, **kwargs):
        calls.append(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(torch, "load", load)
    c = resolve("learned", "pentagon", "medium")  # the shipped student_waypoint.pt
    ev.check_controller(c, {"formation": "pentagon", "field": "medium"})
    assert calls and all(k.get("weights_only") is True for k in calls), calls


@pytest.mark.parametrize("algo", ["ppo", "a2c", "sac", "td3", "ddpg"])
def test_freshly_trained_checkpoints_load_without_trust_and_act_as_sb3_loads_them(algo, tmp_path):
    kw: dict = {"device": "cpu", "seed": 0}
    if algo in ("sac", "td3", "ddpg"):
        kw.update(buffer_size=200, learning_starts=16, batch_size=16)
    elif algo == "ppo":
        kw.update(n_steps=32, batch_size=32, n_epochs=1)
    else:  # a policy_kwargs that SB3 pickles (a class), rebuilt from its text
        kw.update(n_steps=8, policy_kwargs={"activation_fn": torch.nn.ReLU, "net_arch": [32]})
    cls = getattr(sb3, algo.upper())
    model = cls("MlpPolicy", SB3VecEnv(1, field="sparse", seed=0), **kw)
    model.learn(64)
    path = save_checkpoint(model, tmp_path / algo)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        safe, _ = load_checkpoint(path)
    pickled = cls.load(path, device="cpu")
    assert type(safe) is type(pickled)
    _same_actions(safe, pickled)
    _same_actions(safe, model)
    # and the benchmark runs it as a controller, untrusted
    c = resolve(f"learned={path}", "pentagon", "sparse")
    ev.check_controller(c, {"formation": "pentagon", "field": "sparse"})
