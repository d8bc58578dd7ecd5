"""SB3 checkpoints as controllers (``sb3=PATH``, and ``ppo-dnu-pentagon``, the shipped one).

The sidecar (``PATH.json``, written by :func:`fvsa_env.sb3.save_checkpoint`) gives the
algorithm, the mode (central, or shared: one row per co-leader), the env keywords and the
VecNormalize statistics; the policy applies those to the raw observations. A bare SB3 zip
works too: its algorithm is read from the zip, and a policy whose input is one co-leader's
observation is run as a parameter-sharing one.

Nothing is unpickled unless asked: :func:`fvsa_env.sb3.load_checkpoint` rebuilds the model
from the checkpoint's description and reads its weights as tensors only; ``trust=True``
(``--trust-checkpoint``) loads one that needs its pickles (a custom policy class), which
runs any code in the file.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .base import Controller, Policy

__all__ = ["load", "load_policy"]

#: env keywords of a checkpoint that describe its formation: checked, not applied
FORMATION_KEYS = ("formation", "n_agents", "formation_size")


def _policy(
    path: str | Path, trust: bool = False
) -> tuple[Policy, dict[str, Any], tuple[int, ...]]:
    from ..sb3 import UntrustedCheckpoint, load_checkpoint, normalizer

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"learned={path}: no such file")
    try:
        model, meta = load_checkpoint(p, trust=trust)
    except UntrustedCheckpoint:
        raise  # it names the file and --trust-checkpoint
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, EOFError, UnicodeError) as e:
        raise ValueError(f"learned={path}: not a readable SB3 checkpoint ({e})") from None
    except ValueError as e:
        raise ValueError(f"learned={path}: not a readable SB3 checkpoint: {e}") from None
    norm = normalizer(meta)

    def policy(obs: np.ndarray) -> np.ndarray:
        act, _ = model.predict(norm(obs), deterministic=True)
        return np.asarray(act, dtype=np.float32)

    return policy, meta, tuple(int(x) for x in model.observation_space.shape)


def load_policy(path: str | Path, trust: bool = False) -> tuple[Policy, dict[str, Any], bool]:
    """Load an SB3 checkpoint: (policy, env kwargs from its sidecar JSON, shared mode).
    Without a sidecar, ``shared`` is False (the controller then tells it from the policy's
    observation shape). ``trust``: see the module docstring."""
    policy, meta, _shape = _policy(path, trust)
    return policy, dict(meta.get("env_kwargs", {})), bool(meta.get("shared", False))


def load(
    name: str, path: str | Path, tuned_gains: dict[str, Any], trust: bool = False
) -> Controller:
    """The SB3 checkpoint ``path`` as a controller named ``name``: the preset's tuned law
    ``tuned_gains`` under the checkpoint's own law and action settings (its formation is
    checked against the run's, not applied). ``trust``: see the module docstring."""
    policy, meta, shape = _policy(path, trust)
    kw = {
        **tuned_gains,
        **{
            k: v
            for k, v in dict(meta.get("env_kwargs", {})).items()
            if k not in FORMATION_KEYS and v is not None
        },
    }
    return Controller(
        name,
        kw,
        policy,
        bool(meta.get("shared", False)),
        description=f"learned residual ({Path(path).name})",
        obs_shape=shape,
        meta=meta,
    )
