"""The PettingZoo environment under its versioned name, as PettingZoo's own environments
are published (``from fvsa_env import fvsa_v0; env = fvsa_v0.parallel_env()``).

The version suffix changes whenever a change to the environment can change results for the
same seeds and actions (observation layout, reward, dynamics).
"""

from __future__ import annotations

from typing import Any

from .envs.parallel import FVSAParallelEnv, aec_env

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(**kwargs: Any) -> FVSAParallelEnv:
    """The ParallelEnv (agents = co-leaders, ``coleader_<index>``); kwargs as ``FVSA-v0``."""
    return FVSAParallelEnv(**kwargs)


def env(**kwargs: Any):
    """The AEC env (PettingZoo's ``parallel_to_aec`` of :func:`parallel_env`)."""
    return aec_env(**kwargs)


#: PettingZoo's convention: ``raw_env`` is the env before wrappers.
raw_env = env
