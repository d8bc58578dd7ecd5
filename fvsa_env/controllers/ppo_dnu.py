"""``ppo-dnu``: the Δν residual of central PPO on the set network, for any formation.

Each co-leader's residual Δν_j is added to the analytic ν_j of the tuned law of the preset
it runs on (action mode ``nu``); the network (:class:`~fvsa_env.controllers.setnet.SetResidualNet`)
is shared by every co-leader and pooled over the formation, so one checkpoint acts on any
formation and any number of co-leaders. It is trained by :mod:`fvsa_env.training.ppo`
(SB3's PPO on :class:`~fvsa_env.training.ppo.SetPolicy`); this module loads a checkpoint's
weights without SB3 and acts with the deterministic residual.

The pentagon specialist ``ppo-dnu-pentagon`` is another Δν residual: SB3's MLP PPO on
pentagon/medium (an SB3 checkpoint, :mod:`fvsa_env.controllers.checkpoint`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from .._io import checkpoint_sidecar, sidecar_format
from .base import Controller
from .setnet import SetResidualNet

__all__ = ["CHECKPOINT_FORMAT", "is_ppo_dnu", "load", "load_net", "policy_function"]

#: The sidecar format of a ``ppo-dnu`` checkpoint.
CHECKPOINT_FORMAT = "fvsa-env generalist 1"


def policy_function(net: SetResidualNet):
    """The deterministic residual of ``net`` as a function of a raw observation batch
    (num_envs, slots · width), any slot count: returns (num_envs, slots) actions."""

    def policy(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        n = x.shape[0]
        if x.ndim != 2 or x.shape[1] % net.width:
            raise ValueError(
                f"observations of shape {tuple(x.shape)}: expected (num_envs, slots x {net.width})"
            )
        with torch.no_grad():
            mean = net.action_mean(x.reshape(n, -1, net.width))[0]
        return np.clip(mean.numpy(), -1.0, 1.0).astype(np.float32)

    return policy


def load_net(path: str | Path) -> tuple[SetResidualNet, dict[str, Any]]:
    """``(net, sidecar)`` of a checkpoint written by :func:`save` (weights only; no SB3)."""
    import io
    import zipfile

    p = Path(path)
    meta = checkpoint_sidecar(p, CHECKPOINT_FORMAT, "ppo-dnu (Δν residual)")
    net = SetResidualNet(int(meta["k_obstacles"]), int(meta["hidden"]))
    with zipfile.ZipFile(p) as z:
        state = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu", weights_only=True)
    net.load_state_dict({k[len("net.") :]: v for k, v in state.items() if k.startswith("net.")})
    net.eval()
    return net, meta


def is_ppo_dnu(path: str | Path) -> bool:
    """Whether ``path`` has a ``ppo-dnu`` sidecar."""
    return sidecar_format(path) == CHECKPOINT_FORMAT


def load(name: str, path: str | Path, tuned_gains: dict[str, Any]) -> Controller:
    """The residual of checkpoint ``path`` as a controller named ``name``, acting on the
    preset's tuned law ``tuned_gains`` (its sidecar's env keywords on top)."""
    net, meta = load_net(path)
    torch.set_num_threads(1)
    return Controller(
        name,
        {**tuned_gains, **meta.get("env_kwargs", {})},
        policy_function(net),
        description=f"learned residual (ppo-dnu), every formation ({Path(path).name})",
        meta=meta,
    )
