"""A residual co-leader policy for any formation and any number of co-leaders.

One network is shared by every co-leader and is invariant to their order. Each co-leader
sees its own block of the observation: its state (goal error, velocity, R, analytic ν, the
active flag) and its k nearest obstacles, nearest first. The co-leaders' embeddings are
pooled over the formation (masked mean and max over the active slots) into a formation
summary that every co-leader reads. Two rounds of this (embed, pool, embed again
with the summary) give the per-co-leader residual Δν_j; a second tower of the same form
gives the value from its last summary.
Nothing in the network depends on the number of slots: :class:`SetResidualNet` takes
observations of shape (batch, slots, per-slot width) for any slot count, and padding slots
(active flag 0) are masked out of every pooling and of the action likelihood.

SB3 needs fixed spaces, so training pads every environment's observation to a maximum slot
count (:class:`MixedPresetVecEnv`, which also mixes formations and fields in one VecEnv);
:class:`SetPolicy` is the SB3 actor-critic built on the network. At evaluation
:func:`load_policy` returns a plain function of the raw observation batch (num_envs,
slots · width) for any formation, with no padding.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import get_action_dim, get_flattened_obs_dim
from stable_baselines3.common.type_aliases import PyTorchObs
from torch import nn

from . import _core
from .sb3 import OneObjectVecEnv, SB3VecEnv, read_sidecar

#: Width of a co-leader's own block: goal error (2), velocity (2), R (2), ν, active flag.
OWN = 8
#: Width of one obstacle's block: offset (2), radius, clearance, side, present flag.
OBSTACLE = 6
ACTIVE = 7
CHECKPOINT_FORMAT = "fvsa-env generalist 1"


def per_slot(k_obstacles: int) -> int:
    """The per-slot observation width for ``k_obstacles`` observed obstacles."""
    return OWN + OBSTACLE * int(k_obstacles)


def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.Tanh()]
    return nn.Sequential(*layers)


def _pool(h: torch.Tensor, mask: torch.Tensor, dim: int) -> torch.Tensor:
    """Masked mean and max of ``h`` over ``dim`` (mask broadcast on the last axis).
    ``h`` comes from a tanh, so -2 is below every real entry; an all-masked set pools to
    zeros (mean) and -2 (max)."""
    m = mask.unsqueeze(-1)
    mean = (h * m).sum(dim) / m.sum(dim).clamp(min=1.0)
    mx = torch.where(m > 0, h, torch.full_like(h, -2.0)).amax(dim)
    return torch.cat([mean, mx], dim=-1)


class _Tower(nn.Module):
    """Embed every slot, pool over the formation, embed again with the summary, pool."""

    def __init__(self, width: int, h: int) -> None:
        super().__init__()
        self.embed = _mlp([width, h, h])
        self.mix = _mlp([3 * h, h, h])

    def forward(self, x: torch.Tensor, mask: torch.Tensor):
        b, s, _ = x.shape
        h1 = self.embed(x)  # (B, S, h): own block and the k nearest obstacles, nearest first
        c1 = _pool(h1, mask, dim=1)  # (B, 2h): the formation summary
        h2 = self.mix(torch.cat([h1, c1.unsqueeze(1).expand(b, s, -1)], dim=-1))
        return h2, _pool(h2, mask, dim=1)


class SetResidualNet(nn.Module):
    """Per-co-leader residual mean and a formation value from (batch, slots, width)
    observations; permutation-equivariant in the slots (invariant for the value). The
    actor and the critic have towers of their own (no shared trunk: the value loss does
    not move the policy's features)."""

    def __init__(self, k_obstacles: int = 4, hidden: int = 64) -> None:
        super().__init__()
        self.k = int(k_obstacles)
        self.width = per_slot(self.k)
        h = int(hidden)
        self.pi = _Tower(self.width, h)
        self.vf = _Tower(self.width, h)
        self.actor = nn.Sequential(_mlp([3 * h, h]), nn.Linear(h, 1))
        self.critic = nn.Sequential(_mlp([2 * h, h]), nn.Linear(h, 1))
        with torch.no_grad():  # the initial mean residual is exactly 0: the analytic law
            for p in self.actor[-1].parameters():
                p.zero_()

    def _check(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.width:
            raise ValueError(
                f"observations: expected {self.width} features per co-leader slot "
                f"(k_obstacles {self.k}), got {x.shape[-1]}"
            )
        return (x[..., ACTIVE] > 0.5).to(x.dtype)

    def action_mean(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x`` (B, S, width) → (mean (B, S), active mask (B, S))."""
        mask = self._check(x)
        b, s, _ = x.shape
        h, c = self.pi(x, mask)
        mean = self.actor(torch.cat([h, c.unsqueeze(1).expand(b, s, -1)], dim=-1))[..., 0]
        return mean * mask, mask

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (B, S, width) → value (B,)."""
        _, c = self.vf(x, self._check(x))
        return self.critic(c)[..., 0]

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``x`` (B, S, width) → (mean (B, S), value (B,), active mask (B, S))."""
        mean, mask = self.action_mean(x)
        return mean, self.value(x), mask


class SetPolicy(ActorCriticPolicy):
    """SB3 actor-critic on :class:`SetResidualNet`: the flat (padded) observation is read
    as (slots, width); one Gaussian per slot with a shared log-std; padding slots are left
    out of the log-likelihood and the entropy."""

    def __init__(self, *args: Any, k_obstacles: int = 4, hidden: int = 64, **kwargs: Any):
        self._k_obstacles = int(k_obstacles)
        self._hidden = int(hidden)
        kwargs.setdefault("log_std_init", -1.0)
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule) -> None:
        self.net = SetResidualNet(self._k_obstacles, self._hidden)
        w = self.net.width
        dim = get_flattened_obs_dim(self.observation_space)
        slots = get_action_dim(self.action_space)
        if dim % w or dim // w != slots:
            raise ValueError(
                f"SetPolicy: observation size {dim} is not {slots} slots of {w} features"
            )
        self.log_std = nn.Parameter(torch.tensor(float(self.log_std_init)))
        # as SB3's own _build: its optimizer_class is typed as the base Optimizer (no lr)
        self.optimizer = self.optimizer_class(  # type: ignore[call-arg]
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(k_obstacles=self._k_obstacles, hidden=self._hidden)
        return data

    def _slots(self, obs: PyTorchObs) -> torch.Tensor:
        """The flat observations as (B, slots, width)."""
        if not isinstance(obs, torch.Tensor):
            raise TypeError("SetPolicy: observations must be one flat tensor, not a dict")
        return obs.float().reshape(obs.shape[0], -1, self.net.width)

    def _heads(self, obs: PyTorchObs):
        return self.net(self._slots(obs))

    def _logp(self, mean, mask, actions):
        dist = torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))
        return (dist.log_prob(actions) * mask).sum(-1), (dist.entropy() * mask).sum(-1)

    def forward(self, obs: PyTorchObs, deterministic: bool = False):
        mean, value, mask = self._heads(obs)
        if deterministic:
            actions = mean
        else:
            actions = mean + self.log_std.exp() * torch.randn_like(mean) * mask
        logp, _ = self._logp(mean, mask, actions)
        return actions, value.unsqueeze(-1), logp

    def evaluate_actions(self, obs: PyTorchObs, actions: torch.Tensor):
        mean, value, mask = self._heads(obs)
        logp, ent = self._logp(mean, mask, actions)
        return value.unsqueeze(-1), logp, ent

    def predict_values(self, obs: PyTorchObs) -> torch.Tensor:
        return self.net.value(self._slots(obs)).unsqueeze(-1)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> torch.Tensor:
        return self.forward(observation, deterministic)[0]

    def get_distribution(self, obs: PyTorchObs):  # pragma: no cover - not used by PPO here
        raise NotImplementedError("SetPolicy: use forward/evaluate_actions")


# ---------------------------------------------------------------------------------------
# training across presets in one VecEnv


class MixedPresetVecEnv(OneObjectVecEnv):
    """One SB3 VecEnv over several :class:`~fvsa_env.sb3.SB3VecEnv` batches (central
    mode), each with its own formation, field and size; every observation is padded to
    ``max_slots`` co-leader slots (padding slots read as inactive) and every action is cut
    back to the batch's own slots.

    ``specs``: a list of ``(num_envs, env_kwargs)``; ``seed``: batch i's first episodes
    play fields ``seed + 10**6 · i`` on (later episodes come from the engine's stream).
    """

    def __init__(
        self,
        specs: Sequence[tuple[int, dict[str, Any]]],
        max_slots: int,
        seed: int,
        max_episode_steps: int = 600,
        **common: Any,
    ) -> None:

        self.subs = []
        for i, (n, kw) in enumerate(specs):
            sub = SB3VecEnv(
                n,
                max_episode_steps=max_episode_steps,
                seed=int(seed) + 10**6 * i,
                threads=1,
                **{**common, **kw},
            )
            if sub.slots > max_slots:
                raise ValueError(
                    f"max_slots: {kw} has {sub.slots} co-leader slots, more than {max_slots}"
                )
            self.subs.append(sub)
        self.specs = [dict(kw) for _, kw in specs]
        per = {s.per for s in self.subs}
        if len(per) != 1:
            raise ValueError("every batch must observe the same number of obstacles")
        self.per = per.pop()
        self.max_slots = int(max_slots)
        self.counts = [s.num_envs for s in self.subs]
        self.offsets = np.cumsum([0, *self.counts])
        bound = float(_core.OBS_BOUND)
        obs_space = spaces.Box(-bound, bound, (self.max_slots * self.per,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self.max_slots,), np.float32)
        super().__init__(int(self.offsets[-1]), obs_space, act_space)
        self._actions: np.ndarray | None = None

    def _pad(self, obs: np.ndarray) -> np.ndarray:
        out = np.zeros((obs.shape[0], self.max_slots * self.per), dtype=np.float32)
        out[:, : obs.shape[1]] = obs
        return out

    def reset(self):
        obs = [self._pad(s.reset()) for s in self.subs]
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return np.concatenate(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)

    def step_wait(self):
        a = self._actions
        if a is None:
            raise RuntimeError("step_wait() without step_async()")
        obs, rew, done, infos = [], [], [], []
        for s, lo, hi in zip(self.subs, self.offsets[:-1], self.offsets[1:], strict=True):
            s.step_async(a[lo:hi, : s.slots])
            o, r, d, inf = s.step_wait()
            obs.append(self._pad(o))
            rew.append(r)
            done.append(d)
            for info in inf:
                if "terminal_observation" in info:
                    info["terminal_observation"] = self._pad(info["terminal_observation"][None])[0]
            infos.extend(inf)
        return np.concatenate(obs), np.concatenate(rew), np.concatenate(done), infos

    def seed(self, seed: int | None = None):
        return [None for _ in range(self.num_envs)]


# ---------------------------------------------------------------------------------------
# checkpoints and the evaluation policy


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


def save(model: Any, path: str | Path, env_kwargs: dict[str, Any], **extra: Any) -> Path:
    """Save a PPO on :class:`SetPolicy` to ``path`` (.zip) with a sidecar ``.json``:
    the format, ``env_kwargs`` (the residual's action settings; no formation and no gains,
    so every preset runs with its own tuned law) and ``extra``."""
    from ._io import atomic_write, write_text

    p = Path(path)
    if p.suffix != ".zip":
        p = p.with_name(p.name + ".zip")
    with atomic_write(p, "wb") as f:
        model.save(f)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "algo": "ppo",
        "shared": False,
        "generalist": True,
        "env_kwargs": dict(env_kwargs),
        "k_obstacles": model.policy._k_obstacles,
        "hidden": model.policy._hidden,
        **extra,
    }
    write_text(p.with_suffix(".json"), json.dumps(meta, indent=2) + "\n")
    return p


def sidecar_format(path: str | Path) -> str | None:
    """The ``format`` of checkpoint ``path``'s sidecar ``.json`` (None without a readable
    one): which loader a checkpoint needs."""
    try:
        return read_sidecar(path).get("format")
    except (OSError, ValueError):
        return None


def checkpoint_sidecar(path: str | Path, fmt: str, what: str) -> dict[str, Any]:
    """The sidecar of checkpoint ``path``, which must be of format ``fmt`` (else a
    ``ValueError``: not a ``what`` checkpoint)."""
    meta = read_sidecar(path)
    if meta.get("format") != fmt:
        raise ValueError(
            f"{Path(path)}: not a {what} checkpoint (sidecar format {meta.get('format')})"
        )
    return meta


def load_net(path: str | Path) -> tuple[SetResidualNet, dict[str, Any]]:
    """``(net, sidecar)`` of a checkpoint written by :func:`save` (weights only; no SB3)."""
    import io
    import zipfile

    p = Path(path)
    meta = checkpoint_sidecar(p, CHECKPOINT_FORMAT, "generalist")
    net = SetResidualNet(int(meta["k_obstacles"]), int(meta["hidden"]))
    with zipfile.ZipFile(p) as z:
        state = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu", weights_only=True)
    net.load_state_dict({k[len("net.") :]: v for k, v in state.items() if k.startswith("net.")})
    net.eval()
    return net, meta


def is_generalist(path: str | Path) -> bool:
    """Whether ``path`` has a generalist sidecar."""
    return sidecar_format(path) == CHECKPOINT_FORMAT


def load_policy(path: str | Path):
    """``(policy, sidecar)``: the deterministic residual of a generalist checkpoint as a
    function of raw observation batches of any formation."""
    net, meta = load_net(path)
    torch.set_num_threads(1)
    return policy_function(net), meta
