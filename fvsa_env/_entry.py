"""The entry points of the registered ``FVSA-v0``: the in-process environments, or with
``server="host:port"`` their clients on an environment server."""

from __future__ import annotations

from typing import Any


def _remote() -> Any:
    try:
        from . import remote
    except ImportError as e:
        raise ImportError(
            f"server=...: the remote clients need the [remote] extra ({e}); "
            "install fvsa-env[remote]"
        ) from None
    return remote


def make_env(server: str | None = None, **kwargs: Any) -> Any:
    """``gym.make("FVSA-v0", ...)``: :class:`~fvsa_env.envs.single.FVSAEnv`, or with
    ``server`` a :class:`~fvsa_env.remote.RemoteEnv` stepping on that server."""
    if server is None:
        from .envs.single import FVSAEnv

        return FVSAEnv(**kwargs)
    return _remote().RemoteEnv(server, **kwargs)


def make_vector_env(num_envs: int = 1, server: str | None = None, **kwargs: Any) -> Any:
    """``gym.make_vec("FVSA-v0", num_envs=N, ...)``: the native
    :class:`~fvsa_env.envs.vector.FVSAVectorEnv`, or with ``server`` a
    :class:`~fvsa_env.remote.RemoteVectorEnv` on that server's batch."""
    if server is None:
        from .envs.vector import FVSAVectorEnv

        return FVSAVectorEnv(num_envs=num_envs, **kwargs)
    return _remote().RemoteVectorEnv(num_envs=num_envs, server=server, **kwargs)
