"""``student-waypoint``: the planner's student, one co-leader policy for every formation.

The shipped best policy (the benchmark's ``learned``). The privileged planner
(:mod:`fvsa_env.controllers.planner`) reads the whole field, plans one path for
the formation and tracks it with the attract law through a moving waypoint: its residual is
the acceleration bα d + (b + α) ḋ on top of u_a = −(b + α) q̇_j − bα e_j (no ν), d being the
waypoint's shift from the goal. The *student* sees only what the environment observes for
each co-leader: its own block (goal error, velocity, R, ν, active flag) and its k nearest
obstacles, plus a pooled summary of the formation (the set network of
:mod:`fvsa_env.controllers.setnet`: shared by every co-leader, invariant to their order, any number of
slots). For every co-leader j it predicts where the waypoint is, relative to itself,
c_j = d − e_j, and how it moves, ḋ_j, and acts with the planner's residual built from them:

    residual_j = (bα (e_j + c_j) + (b + α) ḋ_j) / scale,
    u_a + residual = −(b + α)(q̇_j − ḋ_j) + bα c_j,

the attract law drawn to the moving point q_j + c_j. With exact predictions the student
*is* the planner (up to the dead bands: a waypoint within ``DEADBAND_SHIFT`` of the goal is
the goal, a waypoint speed below ``DEADBAND_SPEED`` is rest, so that near the goal the
residual is exactly 0 and the attract law converges exactly); what it has to learn is the
planner's path from a local view of the field.

It is trained by DAgger (Ross, Gordon & Bagnell 2011; :mod:`fvsa_env.training.dagger`): at
first the planner drives and labels its own states; then the student drives and the planner
labels every state the student visits (the planner's waypoint follows the formation the
student moves), and the network is fit to all the labels so far. The loss is the Huber loss
(δ = 1) of c_j / ``OFFSET_SCALE`` and ḋ_j / ``SPEED_SCALE`` over the active co-leaders.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .._io import checkpoint_sidecar, sidecar_format
from ..observation import SCALES, slot_feature, slot_index
from . import planner
from .base import Controller
from .setnet import WaypointNet

__all__ = [
    "CHECKPOINT_FORMAT",
    "Expert",
    "WaypointNet",
    "env_kwargs",
    "is_student",
    "load",
    "load_net",
    "policy_function",
    "residual",
    "save",
    "targets",
]

CHECKPOINT_FORMAT = "fvsa-env planner student 1"
#: the network's offset output is c_j / OFFSET_SCALE (m)
OFFSET_SCALE = 1.0
#: the network's velocity output is ḋ_j / SPEED_SCALE (m/s)
SPEED_SCALE = planner.SPEED
#: a predicted waypoint shift e_j + c_j shorter than this (m) is the goal itself, and a
#: predicted waypoint speed below DEADBAND_SPEED (m/s) is rest. The expert's waypoint is
#: the goal whenever the formation is within its lookahead (1.6 m) of it, so a predicted
#: waypoint this close to the goal is that goal; snapped to it, the student's residual is
#: exactly 0 there and the attract law converges exactly. Without the snap, a regression
#: error of a few tenths of a metre near the goal leaves a false equilibrium where the
#: predicted offset vanishes, and the episode times out short of the goal
DEADBAND_SHIFT = 0.5
DEADBAND_SPEED = 0.2
#: the attract law's gains and the residual's scale the student acts with (the planner's)
K_P = planner.GAIN * planner.GAIN
K_D = 2.0 * planner.GAIN

_ACTIVE = slot_index("active")
_GOAL_ERROR = slot_feature("goal_error")


def env_kwargs(k_obstacles: int) -> dict[str, Any]:
    """The env keywords of the student: the planner's law, ``k_obstacles`` observed."""
    return {**planner.ENV_KWARGS, "k_obstacles": int(k_obstacles)}


class Expert:
    """The expert the student imitates: the planner's costs, as feedback. At the start of
    each episode (:meth:`reset`, given the episode's scenario: the expert is privileged) it
    builds the cheapest way to the goal from every cell
    (:class:`fvsa_env.controllers.planner.CostToGo`); at every step its waypoint is the
    point ``LOOKAHEAD`` m along that way from where the formation is, still in its sight
    (pure pursuit: d = that point, ḋ = 0, so the formation moves at about bα/(b + α) ·
    LOOKAHEAD m/s), and the goal itself once it is nearer than that. Unlike the planner's
    waypoint, which waits on its leash along one fixed path, this one depends on the
    current state alone, also in the states the student drives to off any plan: the labels
    DAgger needs, and labels a policy of the state can fit."""

    LOOKAHEAD = planner.SPEED

    def __init__(self, k_obstacles: int = planner.K_OBSTACLES) -> None:
        self.k = int(k_obstacles)
        self.maps: dict[int, planner.CostToGo] = {}

    def reset(self, rows: Sequence[int] | None, scenarios: Sequence[Any]) -> None:
        """Episodes start in ``rows`` (None: every row) on ``scenarios``."""
        rows = range(len(scenarios)) if rows is None else rows
        for i, scn in zip(rows, scenarios, strict=True):
            field = {**planner.read_field(scn), "shift": planner.start_shift(scn)}
            self.maps[int(i)] = planner.CostToGo(field)

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Raw observations (num_envs, slots · width of k observed obstacles) → (d, ḋ),
        each (num_envs, 2)."""
        from ..observation import slots

        blocks = slots(obs, self.k)
        n = len(blocks)
        d = np.zeros((n, 2))
        for i in range(n):
            act = planner.active_slots(blocks[i])
            d[i] = self.maps[i].lookahead(planner.formation_shift(act), self.LOOKAHEAD)
        return d, np.zeros((n, 2))


def targets(obs_slots: np.ndarray, waypoint: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """The network's targets from the planner's waypoint: ``obs_slots`` (B, S, width) raw
    observations, ``waypoint`` d and ``velocity`` ḋ (B, 2) → (B, S, 4)."""
    e = obs_slots[..., _GOAL_ERROR].astype(np.float64) * SCALES["length"]
    c = (waypoint[:, None, :] - e) / OFFSET_SCALE
    v = np.broadcast_to(velocity[:, None, :] / SPEED_SCALE, c.shape)
    active = obs_slots[..., _ACTIVE : _ACTIVE + 1] > 0.5
    return (np.concatenate([c, v], axis=-1) * active).astype(np.float32)


def residual(obs_slots: np.ndarray, out: np.ndarray) -> np.ndarray:
    """The acceleration residual (B, 2 · S), in actions of the planner's scale, from raw
    observations (B, S, width) and network outputs (B, S, 4)."""
    e = obs_slots[..., _GOAL_ERROR].astype(np.float64) * SCALES["length"]
    d = e + out[..., 0:2].astype(np.float64) * OFFSET_SCALE
    v = out[..., 2:4].astype(np.float64) * SPEED_SCALE
    d *= np.hypot(d[..., 0:1], d[..., 1:2]) > DEADBAND_SHIFT
    v *= np.hypot(v[..., 0:1], v[..., 1:2]) > DEADBAND_SPEED
    active = obs_slots[..., _ACTIVE : _ACTIVE + 1] > 0.5
    res = (K_P * d + K_D * v) / planner.RESIDUAL_SCALE * active
    return np.clip(res, -1.0, 1.0).astype(np.float32).reshape(len(res), -1)


def policy_function(net: WaypointNet):
    """The student as a function of raw observation batches (num_envs, slots · width), any
    slot count: returns (num_envs, 2 · slots) actions."""

    def policy(obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] % net.width:
            raise ValueError(
                f"observations of shape {x.shape}: expected (num_envs, slots x {net.width})"
            )
        slots = x.reshape(len(x), -1, net.width)
        with torch.no_grad():
            out = net(torch.from_numpy(slots))[0].numpy()
        return residual(slots, out)

    return policy


def save(net: WaypointNet, path: str | Path, **extra: Any) -> Path:
    """Write the weights to ``path`` (.pt) and the sidecar ``.json`` (the format, the env
    keywords the student acts with, the network's size and ``extra``)."""
    import io

    from .._io import atomic_write, write_text

    p = Path(path)
    if p.suffix != ".pt":
        p = p.with_name(p.name + ".pt")
    buf = io.BytesIO()
    torch.save(net.state_dict(), buf)
    with atomic_write(p, "wb") as f:
        f.write(buf.getvalue())
    meta = {
        "format": CHECKPOINT_FORMAT,
        "generalist": True,
        "env_kwargs": env_kwargs(net.k),
        "k_obstacles": net.k,
        "hidden": net.hidden,
        **extra,
    }
    write_text(p.with_suffix(".json"), json.dumps(meta, indent=2) + "\n")
    return p


def is_student(path: str | Path) -> bool:
    """Whether ``path`` has a student sidecar."""
    return sidecar_format(path) == CHECKPOINT_FORMAT


def load_net(path: str | Path) -> tuple[WaypointNet, dict[str, Any]]:
    """``(net, sidecar)`` of a checkpoint written by :func:`save`."""
    meta = checkpoint_sidecar(path, CHECKPOINT_FORMAT, "student")
    net = WaypointNet(int(meta["k_obstacles"]), int(meta["hidden"]))
    net.load_state_dict(torch.load(Path(path), map_location="cpu", weights_only=True))
    net.eval()
    return net, meta


def load(name: str, path: str | Path, gains: dict[str, Any] | None = None) -> Controller:
    """The student of checkpoint ``path`` as a controller named ``name``: the planner's
    attract law (its sidecar's env keywords) over the run's ``gains``."""
    net, meta = load_net(path)
    torch.set_num_threads(1)
    return Controller(
        name,
        {**(gains or {}), **meta.get("env_kwargs", {})},
        policy_function(net),
        description=f"planner student (student-waypoint), every formation ({Path(path).name})",
        meta=meta,
    )
