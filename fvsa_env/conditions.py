"""Named benchmark conditions: presets of the model's realism settings (env keywords).

A condition is a set of env keywords that every controller of a run gets alike (the
analytic law, the learned policies, the planners): ``python -m fvsa_env evaluate
--condition NAME``, ``examples/evaluate_grid.py --conditions A,B,...`` and
``examples/sweep_gain.py --condition NAME`` (the analytic gains tuned under it, in
``models/tuned_gains_<NAME>.json``). ``clean`` is every keyword at its default: the
benchmark's episodes bit for bit.

The magnitudes are set against the presets' scale: formations of 1 m spacing crossing
15-25 m in 30 s at 1-2 m/s, obstacles of 0.4-2 m radius kept 1.5 m from every start and
goal position, a goal tolerance of 5 cm and 0.1 m/s, and the tuned attract law's gains
α = b = 0.5-1 1/s (a goal error e pulls with bα·e: 5 m/s² at 20 m, 0.25 m/s² at 1 m).

| condition | env keywords | what it stands for |
|---|---|---|
CONDITION_TABLE

Which controllers feel what. The analytic law (ν and the attract law) is part of the
closed-loop ODE and reads the true state: observation noise reaches only the controllers
that act on the observation (the learned policies, the planners' tracking, the
replanner's map). The actuation noise is ``actuator_noise``, an acceleration on every robot
in m/s², not the env's ``action_noise``: that one is in action units, so its physical size
is each controller's residual scale times σ (a Δν of 10σ for the analytic law and the Δν
policies, 200σ m/s² for the planners and their student), and no condition uses it.
The privileged planner plans on the scenario's whole field (the drawn radii included), so
a sensing range limits its ν, not its plan; the replanner maps what it observes. The
disturbance, the actuator noise and limit and the randomized masses, springs and radii act
on every controller's robots alike.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .gains import CLEAN

__all__ = [
    "CLEAN",
    "CONDITIONS",
    "Condition",
    "KEYWORD_UNITS",
    "condition",
    "describe_kwargs",
    "markdown_rows",
    "split_conditions",
]


@dataclass(frozen=True)
class Condition:
    """A named benchmark condition: its env keywords, and what it stands for."""

    name: str
    #: the env keywords every controller of the run gets
    env_kwargs: Mapping[str, float] = field(default_factory=dict)
    #: what the condition means physically (one sentence or two)
    meaning: str = ""

    def kwargs(self) -> dict[str, Any]:
        """The env keywords, as a new dict."""
        return dict(self.env_kwargs)


#: The units of the condition keywords (the env's; "" where there is none).
KEYWORD_UNITS: dict[str, str] = {
    "sensing_range": "m",
    "obs_noise_position": "m",
    "obs_noise_velocity": "m/s",
    "actuator_noise": "m/s²",
    "disturbance_std": "m/s²",
    "disturbance_hold": "s",
    "u_max": "m/s²",
    "randomize_mass": "(factor)",
    "randomize_spring": "(factor)",
    "randomize_radius": "(factor)",
}

_SENSING = {"sensing_range": 5.0}
_NOISY = {"obs_noise_position": 0.05, "obs_noise_velocity": 0.05, "actuator_noise": 0.5}
_DISTURBED = {"disturbance_std": 0.2, "disturbance_hold": 1.0}
_SATURATED = {"u_max": 2.0}
_RANDOMIZED = {"randomize_mass": 1.25, "randomize_spring": 1.25, "randomize_radius": 1.2}

#: The conditions, by name, in the order the tables show them.
CONDITIONS: dict[str, Condition] = {
    c.name: c
    for c in (
        Condition(
            CLEAN,
            {},
            "the paper's ideal robots: exact state, no noise, unlimited sensing and actuation, "
            "nominal masses, springs and radii (the benchmark's episodes, bit for bit)",
        ),
        Condition(
            "sensing-5m",
            _SENSING,
            "onboard range sensing: an obstacle enters ν and the observation once its boundary "
            "is within 5 m of the robot (about 3 s ahead at the 1.6 m/s pace, a fifth to a "
            "third of the 15-25 m course); the farther ones are unseen",
        ),
        Condition(
            "noisy",
            _NOISY,
            "localization of 5 cm (the goal tolerance) and 5 cm/s (3 % of the 1.6 m/s "
            "pace) per axis and step, and actuation noise of 0.5 m/s² per axis and step (a "
            "quarter of the saturated condition's traction limit) on every robot",
        ),
        Condition(
            "disturbed",
            _DISTURBED,
            "an unmodelled force on every robot, 0.2 m/s² (0.02 g: a 1° slope, a gust, wheel "
            "slip) per axis, drawn anew every second: it pushes the formation off its path "
            "near obstacles, and moves its resting point by about 0.2/(bα√n) = 0.36 m per "
            "axis (α = b = 0.5, n = 5), so that it meets the 5 cm goal tolerance only while "
            "a draw is small",
        ),
        Condition(
            "saturated",
            _SATURATED,
            "a traction limit of 2 m/s² (0.2 g) on each robot's commanded acceleration: the "
            "attract law asks more than that over the first metres (bα·e is 5 m/s² at 20 m), "
            "and the avoidance term near obstacles (the tuned law is saturated about a fifth "
            "of the time on pentagon/medium)",
        ),
        Condition(
            "randomized",
            _RANDOMIZED,
            "an uncalibrated fleet and map: each robot's mass and each link's K and C "
            "within ×/÷ 1.25 (payloads, springs), each obstacle's radius within ×/÷ 1.2 "
            "(−17 % to +20 %: up to 0.4 m on the presets' 0.4-2 m radii), drawn anew every "
            "episode",
        ),
        Condition(
            "realistic",
            {**_SENSING, **_NOISY, **_DISTURBED, **_SATURATED, **_RANDOMIZED},
            "every one of the above at once",
        ),
    )
}


def condition(name: str) -> Condition:
    """The condition called ``name``; a ``ValueError`` listing the names otherwise."""
    try:
        return CONDITIONS[name]
    except KeyError:
        raise ValueError(
            f"condition: unknown condition {name!r} (use one of: {', '.join(CONDITIONS)})"
        ) from None


def split_conditions(text: str) -> list[str]:
    """``a,b,c`` as a list of condition names, each checked (:func:`condition`); a name
    twice is a ``ValueError``."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise ValueError("conditions: expected at least one condition name")
    for n in names:
        condition(n)
    if len(set(names)) != len(names):
        raise ValueError(f"conditions: listed twice in {names}")
    return names


def describe_kwargs(kwargs: Mapping[str, Any]) -> str:
    """``key = value unit, ...`` of a condition's env keywords ("defaults" for none)."""
    if not kwargs:
        return "every env keyword at its default"
    return ", ".join(
        f"{k} = {v:g}" + (f" {KEYWORD_UNITS[k]}" if KEYWORD_UNITS.get(k) else "")
        for k, v in kwargs.items()
    )


def markdown_rows() -> str:
    """The rows of the conditions' table (the README's): name, keywords with units, meaning."""

    def keywords(kw: Mapping[str, Any]) -> str:
        return "; ".join(
            f"`{k}` = {v:g}" + (f" {KEYWORD_UNITS[k]}" if KEYWORD_UNITS.get(k) else "")
            for k, v in kw.items()
        )

    return "\n".join(
        f"| `{c.name}` | {keywords(c.env_kwargs) or '— (every keyword at its default)'} "
        f"| {c.meaning} |"
        for c in CONDITIONS.values()
    )


__doc__ = (__doc__ or "").replace("CONDITION_TABLE", markdown_rows())
