"""A controller's rollout of a scenario: ``fvsa_env.simulate(scenario, controller=...)``.

The scenario is played as one episode of the env with the controller's env keywords (its
law over the scenario's own gains: nothing is tuned in), for ``sim.duration`` or until the
episode ends (every agent at its goal, or a contact with ``terminate_on_collision``). The
rollout has the analytic rollout's arrays at every control step; ``controls`` are not
recorded (NaN), and ``metrics`` are the env's metrics of the episode.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..envs.single import FVSAEnv
from ..scenario import Rollout, Scenario
from .base import Controller

__all__ = ["simulate"]


def _scenario(scenario: Scenario | Mapping[str, Any] | str | Path) -> Scenario:
    if isinstance(scenario, (str, Path)):
        return Scenario.load(scenario)
    if isinstance(scenario, Mapping):
        return Scenario.from_dict(scenario)
    if isinstance(scenario, Scenario):
        return scenario
    raise TypeError(f"scenario: expected a Scenario, dict or path, got {type(scenario).__name__}")


def simulate(
    scenario: Scenario | Mapping[str, Any] | str | Path,
    controller: Controller | str,
    duration: float | None = None,
    dt: float | None = None,
    trust: bool = False,
) -> Rollout:
    """Play ``scenario`` with ``controller`` (a :class:`Controller` or a name of
    :func:`fvsa_env.controllers.resolve`, which takes ``trust``); ``duration`` and ``dt``
    override the scenario's ``[sim]`` values."""
    scn = _scenario(scenario)
    sim = {k: float(v) for k, v in (("duration", duration), ("dt", dt)) if v is not None}
    if sim:
        scn = scn.replace(sim=sim)
    if isinstance(controller, str):
        from .registry import resolve

        controller = resolve(controller, scenario=scn, trust=trust)
    from .registry import check_controller

    base = {"scenario": scn, "dt": scn.dt}
    check_controller(controller, base)  # a policy that does not fit fails here, named
    env = FVSAEnv(**{**controller.env_kwargs, **base})
    obs, _ = env.reset(seed=0)
    controller.reset([0], [env.scenario] if controller.needs_scenarios else None)
    steps = int(round(scn.duration / scn.dt))
    pos, vel = [env.positions.copy()], [env.velocities.copy()]
    substeps = []
    for _ in range(steps):
        obs, _r, terminated, _trunc, _info = env.step(controller.act(obs[None])[0])
        pos.append(env.positions.copy())
        vel.append(env.velocities.copy())
        substeps.append(int(env._core.last_substeps))
        if terminated:
            break
    metrics = env.metrics()
    goals = env.goals.copy()
    env.close()
    positions = np.asarray(pos)
    return Rollout(
        t=scn.dt * np.arange(len(positions)),
        positions=positions,
        velocities=np.asarray(vel),
        controls=np.full_like(positions, np.nan),
        goals=goals,
        coleaders=np.asarray(scn.coleaders),
        metrics=metrics,
        scenario=scn,
        substeps=int(sum(substeps)),
        substeps_per_step=np.asarray(substeps, dtype=np.int64),
        extra={"controller": controller.name, "description": controller.description},
    )
