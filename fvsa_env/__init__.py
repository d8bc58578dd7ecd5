"""fvsa-env: flexible virtual structure (FVSA) multi-robot formation control.

A Rust engine steps n planar robots chained by stiff virtual spring-dampers in X and Y
order; the border robots (co-leaders) follow the paper's Lyapunov law with the regulating
function ν that bends their path around obstacles. On top: Gymnasium (``FVSA-v0``),
PettingZoo and vector environments for learning residual controllers (a Δν on ν, or an
acceleration), the controllers themselves (:mod:`fvsa_env.controllers`: the analytic
variants, the privileged planner, the planner's student, PPO residuals, SB3 checkpoints and
your own callables) and the benchmark that compares them (:mod:`fvsa_env.benchmark`).
Every environment can also be served over dm_env_rpc (``fvsa_env.serve``, clients in
``fvsa_env.remote``). The paper's example scenarios ship as :mod:`fvsa_env.scenarios`
(``Scenario.load("fig3")``).
"""

from __future__ import annotations

from typing import Any

from . import scenarios
from ._core import MAX_EPISODE_STEPS, __version__
from .scenario import Rollout, Scenario
from .scenario import simulate as _simulate_analytic
from .server import ServerHandle, serve

__all__ = [
    "Rollout",
    "Scenario",
    "ServerHandle",
    "simulate",
    "serve",
    "scenarios",
    "parallel_env",
    "env",
    "__version__",
]


def _register() -> None:
    try:
        import gymnasium
    except ImportError:  # gymnasium is an optional extra
        return
    if "FVSA-v0" not in gymnasium.registry:
        gymnasium.register(
            id="FVSA-v0",
            entry_point="fvsa_env._entry:make_env",
            vector_entry_point="fvsa_env._entry:make_vector_env",
            max_episode_steps=MAX_EPISODE_STEPS,
        )


_register()


def simulate(
    scenario: Any,
    duration: float | None = None,
    dt: float | None = None,
    dense: bool = False,
    controller: Any = None,
) -> Rollout:
    """Simulate a scenario (a :class:`Scenario`, a dict, or a path to a TOML/JSON file).

    Without ``controller``: the analytic law (:func:`fvsa_env.scenario.simulate`; ``dense``
    also returns every integrator substep). With ``controller`` (a name such as
    ``"learned"``, ``"planner"`` or ``"module:callable"``, or a
    :class:`~fvsa_env.controllers.Controller`): the scenario played by that controller as
    one env episode (:func:`fvsa_env.controllers.rollout.simulate`).
    """
    if controller is None:
        return _simulate_analytic(scenario, duration=duration, dt=dt, dense=dense)
    if dense:
        raise ValueError("dense: only for the analytic law (controller=None)")
    from .controllers.rollout import simulate as simulate_with

    return simulate_with(scenario, controller, duration=duration, dt=dt)


def parallel_env(**kwargs: Any):
    """The PettingZoo ParallelEnv (agents = co-leaders, ``coleader_<index>``); the same as
    ``fvsa_env.fvsa_v0.parallel_env``."""
    from .fvsa_v0 import parallel_env

    return parallel_env(**kwargs)


def env(**kwargs: Any):
    """The PettingZoo AEC env; the same as ``fvsa_env.fvsa_v0.env``."""
    from .fvsa_v0 import env

    return env(**kwargs)
