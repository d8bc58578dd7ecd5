"""Clients of an FVSA environment server (``fvsa-env serve``, :func:`fvsa_env.serve`),
on DeepMind's dm_env_rpc Python client (the ``[remote]`` extra):

- :class:`RemoteEnv`: a ``gymnasium.Env``, also ``gym.make("FVSA-v0", server="host:port")``;
- :class:`RemoteVectorEnv`: a ``gymnasium.vector.VectorEnv`` on the server's native batch,
  also ``gym.make_vec("FVSA-v0", num_envs=N, server="host:port")``;
- :class:`RemoteParallelEnv`: a PettingZoo ``ParallelEnv``.

For dm_env, use ``dm_env_rpc.v1.dm_env_adaptor`` on a world of one environment directly;
docs/serve.md has the settings and tensors.
"""

from ._client import Client
from .envs import RemoteEnv, RemoteParallelEnv, RemoteVectorEnv

__all__ = ["Client", "RemoteEnv", "RemoteParallelEnv", "RemoteVectorEnv"]
