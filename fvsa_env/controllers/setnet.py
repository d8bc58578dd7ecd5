"""Set networks over the co-leader slots (torch only; no SB3).

One network is shared by every co-leader and is invariant to their order. Each co-leader
sees its own block of the observation and its k nearest obstacles
(:mod:`fvsa_env.observation`); the co-leaders' embeddings are pooled over the formation
(masked mean and max over the active slots) into a formation summary that every co-leader
reads. Nothing depends on the number of slots: a network takes observations of shape
(batch, slots, per-slot width) for any slot count, and padding slots (active flag 0) are
masked out of every pooling.

:class:`SetResidualNet` is the Δν residual's actor-critic (``ppo-dnu``), :class:`WaypointNet`
the planner student's waypoint regressor (``student-waypoint``).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from ..observation import per_slot, slot_index

__all__ = ["SetResidualNet", "Tower", "WaypointNet", "active_mask", "mlp", "pool"]

#: The active flag's column in a slot.
ACTIVE = slot_index("active")


def mlp(sizes: Sequence[int]) -> nn.Sequential:
    """Linear layers of ``sizes``, each followed by a tanh."""
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(a, b), nn.Tanh()]
    return nn.Sequential(*layers)


def pool(h: torch.Tensor, mask: torch.Tensor, dim: int) -> torch.Tensor:
    """Masked mean and max of ``h`` over ``dim`` (mask broadcast on the last axis).
    ``h`` comes from a tanh, so -2 is below every real entry; an all-masked set pools to
    zeros (mean) and -2 (max)."""
    m = mask.unsqueeze(-1)
    mean = (h * m).sum(dim) / m.sum(dim).clamp(min=1.0)
    mx = torch.where(m > 0, h, torch.full_like(h, -2.0)).amax(dim)
    return torch.cat([mean, mx], dim=-1)


def active_mask(x: torch.Tensor, width: int, k: int) -> torch.Tensor:
    """The active slots of ``x`` (B, S, width) as a float mask (B, S); a ``ValueError`` if
    the slots are not ``width`` wide (k observed obstacles)."""
    if x.shape[-1] != width:
        raise ValueError(
            f"observations: expected {width} features per co-leader slot "
            f"(k_obstacles {k}), got {x.shape[-1]}"
        )
    return (x[..., ACTIVE] > 0.5).to(x.dtype)


class Tower(nn.Module):
    """Embed every slot, pool over the formation, embed again with the summary, pool."""

    def __init__(self, width: int, h: int) -> None:
        super().__init__()
        self.embed = mlp([width, h, h])
        self.mix = mlp([3 * h, h, h])

    def forward(self, x: torch.Tensor, mask: torch.Tensor):
        b, s, _ = x.shape
        h1 = self.embed(x)  # (B, S, h): own block and the k nearest obstacles, nearest first
        c1 = pool(h1, mask, dim=1)  # (B, 2h): the formation summary
        h2 = self.mix(torch.cat([h1, c1.unsqueeze(1).expand(b, s, -1)], dim=-1))
        return h2, pool(h2, mask, dim=1)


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
        self.pi = Tower(self.width, h)
        self.vf = Tower(self.width, h)
        self.actor = nn.Sequential(mlp([3 * h, h]), nn.Linear(h, 1))
        self.critic = nn.Sequential(mlp([2 * h, h]), nn.Linear(h, 1))
        with torch.no_grad():  # the initial mean residual is exactly 0: the analytic law
            for p in self.actor[-1].parameters():
                p.zero_()

    def action_mean(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x`` (B, S, width) → (mean (B, S), active mask (B, S))."""
        mask = active_mask(x, self.width, self.k)
        b, s, _ = x.shape
        h, c = self.pi(x, mask)
        mean = self.actor(torch.cat([h, c.unsqueeze(1).expand(b, s, -1)], dim=-1))[..., 0]
        return mean * mask, mask

    def value(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` (B, S, width) → value (B,)."""
        _, c = self.vf(x, active_mask(x, self.width, self.k))
        return self.critic(c)[..., 0]

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``x`` (B, S, width) → (mean (B, S), value (B,), active mask (B, S))."""
        mean, mask = self.action_mean(x)
        return mean, self.value(x), mask


class WaypointNet(nn.Module):
    """(batch, slots, width) observations → (batch, slots, 4): each co-leader's predicted
    waypoint offset and waypoint velocity (scaled, see :mod:`fvsa_env.controllers.student`);
    permutation-equivariant in the slots, padding slots masked out of the pooling and
    zeroed in the output."""

    def __init__(self, k_obstacles: int = 4, hidden: int = 128) -> None:
        super().__init__()
        self.k = int(k_obstacles)
        self.hidden = int(hidden)
        self.width = per_slot(self.k)
        h = self.hidden
        self.tower = Tower(self.width, h)
        self.head = nn.Sequential(mlp([3 * h, h]), nn.Linear(h, 4))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x`` (B, S, width) → (outputs (B, S, 4), active mask (B, S))."""
        mask = active_mask(x, self.width, self.k)
        b, s, _ = x.shape
        h, c = self.tower(x, mask)
        out = self.head(torch.cat([h, c.unsqueeze(1).expand(b, s, -1)], dim=-1))
        return out * mask.unsqueeze(-1), mask
