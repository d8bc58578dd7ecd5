"""The connection to an FVSA environment server: a dm_env_rpc ``Connection`` with the
project's errors, settings packing and properties.

Errors: a refused request raises the exception the in-process environment raises for the
same input (``ValueError``, ``TypeError``, …: the server names it in the status); a stream
that breaks (the server stopped, the network went away, the client was idle too long)
raises ``ConnectionError`` naming the server and the gRPC status; a wrong or missing token
raises ``PermissionError``.
"""

from __future__ import annotations

import builtins
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import grpc
import numpy as np
from dm_env_rpc.v1 import connection as dm_connection
from dm_env_rpc.v1 import dm_env_rpc_pb2, tensor_utils
from dm_env_rpc.v1 import error as dm_error
from dm_env_rpc.v1.extensions import properties_pb2
from google.protobuf import any_pb2

from .. import _core
from ..scenario import Scenario, _plain

#: The status detail in which the server names the Python exception class.
EXCEPTION_TYPE_URL = "type.googleapis.com/fvsa_env.PythonException"

#: Exceptions a refusal may name (anything else is raised as RuntimeError).
_EXCEPTIONS = {
    name: getattr(builtins, name)
    for name in (
        "ValueError",
        "TypeError",
        "KeyError",
        "MemoryError",
        "RuntimeError",
        "OSError",
        "PermissionError",
    )
}

#: Observation names of a world, uid = index + 1 (the engine's list).
OBSERVATIONS: tuple[str, ...] = tuple(_core.SERVE_OBSERVATIONS)
UID = {name: i + 1 for i, name in enumerate(OBSERVATIONS)}


def _refusal(e: dm_error.DmEnvRpcError) -> Exception:
    kind = "RuntimeError"
    for d in e.details:
        if d.type_url == EXCEPTION_TYPE_URL:
            kind = d.value.decode()
    cls = _EXCEPTIONS.get(kind, RuntimeError)
    return cls(e.message)


class Client:
    """One stream to a server (``host:port``), with the project's error mapping.

    ``token``: the server's shared secret (sent as ``authorization: Bearer <token>``).
    ``tls``: ``True`` for TLS with the system's roots, or the PEM bytes (or path) of the
    certificate to trust; ``None`` for plain TCP (loopback). ``timeout``: seconds to wait
    for the server to answer the connection.
    """

    def __init__(
        self,
        server: str,
        *,
        token: str | None = None,
        tls: bool | bytes | str | Path | None = None,
        timeout: float = 10.0,
    ) -> None:
        if not isinstance(server, str) or ":" not in server:
            raise ValueError(f"server: expected 'host:port', got {server!r}")
        self.server = server
        options = [
            ("grpc.max_receive_message_length", -1),
            ("grpc.max_send_message_length", -1),
        ]
        if tls is None or tls is False:
            channel = grpc.insecure_channel(server, options=options)
        else:
            roots = None
            if isinstance(tls, (str, Path)):
                roots = Path(tls).read_bytes()
            elif isinstance(tls, bytes):
                roots = tls
            channel = grpc.secure_channel(
                server, grpc.ssl_channel_credentials(root_certificates=roots), options=options
            )
        self._channel = channel
        try:
            grpc.channel_ready_future(channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            channel.close()
            raise ConnectionError(
                f"server: no FVSA environment server answered at {server} within {timeout} s"
            ) from None
        metadata = [("authorization", f"Bearer {token}")] if token else None
        self._conn: dm_connection.Connection | None = dm_connection.Connection(
            channel, metadata=metadata
        )

    def send(self, request: Any) -> Any:
        """Send one request and return its response (errors mapped, see the module)."""
        if self._conn is None:
            raise ConnectionError(f"the connection to {self.server} is closed")
        try:
            return self._conn.send(request)
        except dm_error.DmEnvRpcError as e:
            raise _refusal(e) from None
        except StopIteration:
            self.close()
            raise ConnectionError(f"the FVSA server at {self.server} ended the stream") from None
        except grpc.RpcError as e:
            self.close()
            code = e.code() if hasattr(e, "code") else None
            details = e.details() if hasattr(e, "details") else str(e)
            if code == grpc.StatusCode.UNAUTHENTICATED:
                raise PermissionError(f"server {self.server}: {details}") from None
            name = code.name if code is not None else "UNKNOWN"
            raise ConnectionError(
                f"the FVSA server at {self.server} closed the stream ({name}: {details})"
            ) from None

    def read_property(self, key: str) -> Any:
        """A property of the joined world (the protocol's properties extension)."""
        req = properties_pb2.PropertyRequest(
            read_property=properties_pb2.ReadPropertyRequest(key=key)
        )
        packed = any_pb2.Any()
        packed.Pack(req)
        resp_any = self.send(packed)
        resp = properties_pb2.PropertyResponse()
        resp_any.Unpack(resp)
        return tensor_utils.unpack_tensor(resp.read_property.value)

    def close(self) -> None:
        """Close the stream and the channel; the server frees what this client held."""
        self._conn = None
        if self._channel is not None:
            self._channel.close()
            self._channel = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: nothing left to close
            pass


def setting(key: str, value: Any) -> Any:
    """A keyword argument as a dm_env_rpc settings tensor.

    Strings, bools, integers and floats are scalars of their type (an integer seed of 2^63
    or more goes as uint64); a table (``field``, ``reward_weights``) is JSON text; a fixed
    ``scenario`` (a :class:`~fvsa_env.Scenario`, a dict or a file path) is checked here as
    locally and sent as its JSON text; an array (an n x 2 ``formation``) is a float64
    tensor of its shape.
    """
    if key == "scenario":
        if isinstance(value, Scenario):
            scn = value
        elif isinstance(value, Mapping):
            scn = Scenario.from_dict(value)
        else:
            scn = Scenario.load(value)
        return tensor_utils.pack_tensor(scn.to_text("json"))
    if isinstance(value, (bool, np.bool_)):
        return tensor_utils.pack_tensor(bool(value))
    if isinstance(value, (int, np.integer)):
        v = int(value)
        if v >= 2**63:
            return tensor_utils.pack_tensor(np.uint64(v))
        return tensor_utils.pack_tensor(np.int64(v))
    if isinstance(value, (float, np.floating)):
        return tensor_utils.pack_tensor(np.float64(value))
    if isinstance(value, str):
        return tensor_utils.pack_tensor(value)
    if isinstance(value, Mapping):
        return tensor_utils.pack_tensor(json.dumps(_plain(value, key)))
    arr = np.asarray(value)
    if arr.dtype.kind in "fiu" and arr.ndim >= 1:
        return tensor_utils.pack_tensor(arr.astype(np.float64))
    raise TypeError(f"{key}: cannot send {type(value).__name__} to the server")


def world_settings(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """Settings tensors of every given (not None) keyword."""
    return {k: setting(k, v) for k, v in kwargs.items() if v is not None}


def create_and_join(client: Client, settings: dict[str, Any]) -> tuple[str, Any]:
    """Create a world with ``settings`` and join it; returns its name and specs."""
    name = client.send(dm_env_rpc_pb2.CreateWorldRequest(settings=settings)).world_name
    specs = client.send(dm_env_rpc_pb2.JoinWorldRequest(world_name=name)).specs
    return name, specs


def seed_settings(seed: int | None) -> dict[str, Any]:
    """Reset settings carrying ``seed`` (none for None)."""
    if seed is None:
        return {}
    return {"seed": tensor_utils.pack_tensor(np.uint64(seed))}


def metrics_dict(row: np.ndarray) -> dict[str, Any]:
    """A metrics row (counts as exact floats, None as NaN) as the engine's typed dict."""
    out: dict[str, Any] = {}
    for name, kind, x in zip(_core.METRIC_NAMES, _core.METRIC_KINDS, row.tolist(), strict=True):
        if kind == "count":
            out[name] = int(x)
        elif kind == "maybe":
            out[name] = None if x != x else x
        else:
            out[name] = x
    return out
