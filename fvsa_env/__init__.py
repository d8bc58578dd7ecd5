"""fvsa-env: flexible virtual structure (FVSA) multi-robot formation control.

A Rust engine steps n planar robots chained by stiff virtual spring-dampers in X and Y
order; the border robots (co-leaders) follow the paper's Lyapunov law with the regulating
function ν that bends their path around obstacles. On top: Gymnasium (``FVSA-v0``),
PettingZoo and vector environments for learning a residual on ν, in process or served over
dm_env_rpc (``fvsa_env.serve``, clients in ``fvsa_env.remote``).
"""

from __future__ import annotations

from typing import Any

from ._core import __version__
from .scenario import Rollout, Scenario, simulate
from .server import ServerHandle, serve

__all__ = [
    "Rollout",
    "Scenario",
    "ServerHandle",
    "simulate",
    "serve",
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
            max_episode_steps=600,
        )


_register()


def parallel_env(**kwargs: Any):
    """The PettingZoo ParallelEnv (agents = co-leaders, ``coleader_<index>``); the same as
    ``fvsa_env.fvsa_v0.parallel_env``."""
    from .fvsa_v0 import parallel_env

    return parallel_env(**kwargs)


def env(**kwargs: Any):
    """The PettingZoo AEC env; the same as ``fvsa_env.fvsa_v0.env``."""
    from .fvsa_v0 import env

    return env(**kwargs)
