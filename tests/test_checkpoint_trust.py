"""Checkpoints load without running code from them: an SB3 zip is rebuilt from its
description and its weights are read as tensors only; a pickle in it runs only with
``trust=True`` / ``--trust-checkpoint``, which says so. The shipped checkpoints load this
way and act as SB3's own loader makes them act."""

from __future__ import annotations

import base64
import io
import json
import pickle
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
import stable_baselines3 as sb3
import torch

from fvsa_env import benchmark as ev
from fvsa_env.controllers import resolve
from fvsa_env.sb3 import SB3VecEnv, UntrustedCheckpoint, load_checkpoint, save_checkpoint
from tests.helpers.common import run_cli


class _Payload:
    """Unpickling this writes ``marker``: what a malicious checkpoint's author would run."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def _payload(marker: Path) -> str:
    return base64.b64encode(pickle.dumps(_Payload(marker))).decode()


def _rewrite(src: Path, dst: Path, edit) -> Path:
    """A copy of zip ``src`` at ``dst`` with ``edit(data)`` applied to its JSON data."""
    with zipfile.ZipFile(src) as z:
        items = {n: z.read(n) for n in z.namelist()}
    data = json.loads(items["data"])
    edit(data)
    items["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(dst, "w") as z:
        for n, b in items.items():
            z.writestr(n, b)
    return dst


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """A small PPO checkpoint with its sidecar (pentagon, sparse)."""
    d = tmp_path_factory.mktemp("ckpt")
    model = sb3.PPO("MlpPolicy", SB3VecEnv(1, field="sparse", seed=0), device="cpu", seed=0)
    return save_checkpoint(model, d / "tiny.zip")


def _obs(width: int, rows: int = 16) -> np.ndarray:
    return np.random.default_rng(0).uniform(-3, 3, (rows, width)).astype(np.float32)


def test_a_pickle_in_the_policy_class_does_not_run_without_trust(tiny, tmp_path):
    marker = tmp_path / "ran"
    evil = tmp_path / "evil.zip"

    def edit(data):  # the class's text still names SB3's policy; its pickle is the payload
        data["policy_class"][":serialized:"] = _payload(marker)

    _rewrite(tiny, evil, edit)
    model, _ = load_checkpoint(evil)
    assert not marker.exists(), "loading ran the checkpoint's pickle"
    good, _ = load_checkpoint(tiny)
    obs = _obs(good.observation_space.shape[0])
    assert np.array_equal(
        model.predict(obs, deterministic=True)[0], good.predict(obs, deterministic=True)[0]
    )
    c = resolve(f"learned={evil}", "pentagon", "sparse")
    ev.check_controller(c, {"formation": "pentagon", "field": "sparse"})
    assert not marker.exists()
    # trusted, the same file runs its code, and a warning says that it was unpickled
    with pytest.warns(UserWarning, match="pickle"), pytest.raises(TypeError):
        load_checkpoint(evil, trust=True)
    assert marker.read_text() == "ran", "the payload is real: SB3's own loader runs it"


def test_a_pickle_anywhere_else_is_refused_without_trust(tiny, tmp_path):
    marker = tmp_path / "ran"
    evil = tmp_path / "evil.zip"

    def edit(data):
        data["extra"] = {":type:": "<class 'object'>", ":serialized:": _payload(marker)}

    _rewrite(tiny, evil, edit)
    with pytest.raises(UntrustedCheckpoint, match=r"'extra'.*pickle"):
        load_checkpoint(evil)
    with pytest.raises(ValueError, match=r"learned=.*--trust-checkpoint"):
        resolve(f"learned={evil}", "pentagon", "sparse")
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
    assert not marker.exists()


def test_a_custom_policy_class_needs_trust(tiny, tmp_path):
    other = tmp_path / "custom.zip"

    def edit(data):
        data["policy_class"]["__module__"] = "mypolicies"

    _rewrite(tiny, other, edit)
    with pytest.raises(UntrustedCheckpoint, match="mypolicies"):
        load_checkpoint(other)


def test_the_cli_runs_no_pickle_unless_told(tiny, tmp_path):
    marker = tmp_path / "ran"
    evil = _rewrite(
        tiny,
        tmp_path / "evil.zip",
        lambda d: d["policy_class"].update({":serialized:": _payload(marker)}),
    )
    args = ("evaluate", "--controllers", f"learned={evil}", "--field", "sparse")
    r = run_cli(*args, "--episodes", "2", "--num-envs", "2", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert not marker.exists()
    r = run_cli(*args, "--episodes", "2", "--no-progress", "--trust-checkpoint")
    assert marker.exists()
    assert "warning:" in r.stderr and "pickle" in r.stderr, r.stderr


@pytest.mark.parametrize("algo", ["a2c", "sac", "td3", "ddpg"])
def test_every_algorithm_loads_as_tensors_and_acts_as_sb3_loads_it(algo, tmp_path):
    kw: dict = {"device": "cpu", "seed": 0}
    if algo in ("sac", "td3", "ddpg"):
        kw.update(buffer_size=100, learning_starts=10)
    else:  # a policy_kwargs that SB3 pickles (a class), rebuilt from its text
        kw["policy_kwargs"] = {"activation_fn": torch.nn.ReLU, "net_arch": [32]}
    model = getattr(sb3, algo.upper())("MlpPolicy", SB3VecEnv(1, field="sparse", seed=0), **kw)
    path = save_checkpoint(model, tmp_path / algo)
    safe, _ = load_checkpoint(path)
    with pytest.warns(UserWarning, match="pickle"):
        trusted, _ = load_checkpoint(path, trust=True)
    assert type(safe) is type(trusted)
    obs = _obs(model.observation_space.shape[0])
    want = trusted.predict(obs, deterministic=True)[0]
    assert np.array_equal(safe.predict(obs, deterministic=True)[0], want)
    assert np.abs(want).max() > 0, "an untrained policy still acts (the test compares values)"


def test_the_shipped_specialist_acts_as_sb3_loads_it():
    path = ev.SHIPPED_PPO_DNU_PENTAGON
    safe, meta = load_checkpoint(path)
    assert meta["algo"] == "ppo"
    with pytest.warns(UserWarning, match="pickle"):
        trusted, _ = load_checkpoint(path, trust=True)
    obs = _obs(safe.observation_space.shape[0], rows=256)
    assert np.array_equal(
        safe.predict(obs, deterministic=True)[0], trusted.predict(obs, deterministic=True)[0]
    )
