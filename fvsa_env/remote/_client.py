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
from dm_env_rpc.v1 import dm_env_rpc_pb2, message_utils, tensor_utils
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
    for the server to answer the connection. ``transport``: ``"native"`` (the engine's own
    Rust client, the GIL released while a request travels: the fast one) or ``"grpc"``
    (dm_env_rpc's ``Connection`` on grpcio). Both carry the same dm_env_rpc messages, built
    and read with dm_env_rpc's Python modules.
    """

    def __init__(
        self,
        server: str,
        *,
        token: str | None = None,
        tls: bool | bytes | str | Path | None = None,
        timeout: float = 10.0,
        transport: str = "native",
    ) -> None:
        if not isinstance(server, str) or ":" not in server:
            raise ValueError(f"server: expected 'host:port', got {server!r}")
        if transport not in ("native", "grpc"):
            raise ValueError(f"transport: must be 'native' or 'grpc', got {transport!r}")
        self.server = server
        self.transport = transport
        roots = None
        if isinstance(tls, (str, Path)):
            path = Path(tls)
            if not path.is_file():
                raise FileNotFoundError(f"tls: no such certificate file: {str(path)!r}")
            roots = path.read_bytes()
        elif isinstance(tls, bytes):
            roots = tls
        use_tls = tls is not None and tls is not False
        self._channel: Any = None
        self._conn: Any = None
        self._native: Any = None
        if transport == "native":
            self._native = _core.Client(
                server, token=token or None, tls=use_tls, tls_roots=roots, timeout=float(timeout)
            )
            return
        options = [
            ("grpc.max_receive_message_length", -1),
            ("grpc.max_send_message_length", -1),
        ]
        if use_tls:
            creds = grpc.ssl_channel_credentials(root_certificates=roots)
            channel = grpc.secure_channel(server, creds, options=options)
        else:
            channel = grpc.insecure_channel(server, options=options)
        self._channel = channel
        try:
            grpc.channel_ready_future(channel).result(timeout=timeout)
        except grpc.FutureTimeoutError:
            channel.close()
            raise ConnectionError(
                f"server {server}: no FVSA environment server answered within {timeout} s"
            ) from None
        metadata = [("authorization", f"Bearer {token}")] if token else None
        self._conn = dm_connection.Connection(channel, metadata=metadata)

    def send(self, request: Any) -> Any:
        """Send one request and return its response (errors mapped, see the module)."""
        if self._native is not None:
            env_req, field = message_utils.pack_environment_request(request)
            raw = self._native.send(env_req.SerializeToString())
            resp = dm_env_rpc_pb2.EnvironmentResponse.FromString(raw)
            try:
                return message_utils.unpack_environment_response(resp, field)
            except dm_error.DmEnvRpcError as e:
                raise _refusal(e) from None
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
                raise PermissionError(f"the FVSA server at {self.server}: {details}") from None
            name = code.name if code is not None else "UNKNOWN"
            raise ConnectionError(
                f"the FVSA server at {self.server}: closed the stream ({name}: {details})"
            ) from None

    def step(self, call: StepCall, action: np.ndarray | None) -> Any:
        """One ``StepRequest`` of ``call``'s shape with ``action`` (None: no action, as on
        the first step of a sequence); returns the ``StepResponse``."""
        if self._native is None:
            req = dm_env_rpc_pb2.StepRequest(requested_observations=call.uids)
            if action is not None:
                req.actions[1].CopyFrom(pack_f32(action))
            return self.send(req)
        return _read_step(self._native.send(call.request_bytes(action)))

    def step_values(self, call: StepCall, action: np.ndarray) -> tuple[int, list[Any]]:
        """One step of a single environment with the float32 ``action`` (checked finite,
        naming the index, and clipped to [-1, 1] as locally): ``(state, values)``, one
        value per uid of ``call`` (an array for a tensor with a shape, a Python scalar for
        a scalar). The native transport assembles and reads the messages in Rust, the
        GIL released while the request travels; a response it does not read (a refusal)
        is read here."""
        if self._native is not None:
            r = self._native.step_values(action, call.uids)
            if not isinstance(r, bytes):
                return r
            step = _read_step(r)
        else:
            check_finite(action, "action")
            step = self.step(call, np.clip(action, -1.0, 1.0))
        values = []
        for u in call.uids:
            v = unpack(step.observations[u])
            values.append(v.item() if np.ndim(v) == 0 else v)
        return step.state, values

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
        """Close the stream; the server frees what this client held."""
        if self._native is not None:
            self._native.close()
        self._conn = None
        if self._channel is not None:
            self._channel.close()
            self._channel = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: nothing left to close
            pass


def _read_step(raw: bytes) -> Any:
    """The ``StepResponse`` of a serialized ``EnvironmentResponse`` (a refusal raised as
    the module says)."""
    resp = dm_env_rpc_pb2.EnvironmentResponse.FromString(raw)
    if resp.WhichOneof("payload") == "step":
        return resp.step
    try:
        return message_utils.unpack_environment_response(resp, "step")
    except dm_error.DmEnvRpcError as e:
        raise _refusal(e) from None


def check_finite(a: np.ndarray, name: str) -> None:
    """The local engine's ValueError for a NaN or infinite action, naming the index (the
    value spelled as the engine spells it: NaN, inf, -inf)."""
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        where = ", ".join(map(str, idx))
        shown = "NaN" if np.isnan(a[idx]) else ("inf" if a[idx] > 0 else "-inf")
        raise ValueError(f"{name}[{where}]: must be finite, got {shown}")


def _payload_bytes(sub: Any) -> memoryview:
    """The packed bytes of a repeated fixed-width field (field 1 of FloatArray /
    DoubleArray / BoolArray): the message serialized, past its tag and length varint. The
    protobuf runtime copies them in C, where turning the field into Python numbers would
    cost a Python object per element."""
    raw = memoryview(sub.SerializeToString())
    if len(raw) == 0:
        return raw
    i = 1
    while raw[i] & 0x80:
        i += 1
    return raw[i + 1 :]


def unpack(t: Any) -> Any:
    """A tensor as a (writable) numpy array, as ``tensor_utils.unpack_tensor`` gives it,
    with float32, float64 and bool payloads read from their packed bytes."""
    kind = t.WhichOneof("payload")
    if kind == "floats":
        a = np.frombuffer(_payload_bytes(t.floats), "<f4").astype(np.float32)
    elif kind == "doubles":
        a = np.frombuffer(_payload_bytes(t.doubles), "<f8").astype(np.float64)
    elif kind == "bools":
        a = np.frombuffer(_payload_bytes(t.bools), np.uint8).astype(bool)
    else:
        return tensor_utils.unpack_tensor(t)
    shape = list(t.shape)
    if not shape:
        return a[0] if a.size == 1 else a
    return a.reshape(shape)


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


class StepCall:
    """The bytes of an ``EnvironmentRequest`` carrying a ``StepRequest`` with one float32
    ``action`` (uid 1) and the observations ``uids``, assembled from the action's bytes in
    protobuf's wire format (the message ``dm_env_rpc_pb2`` would serialize, byte for byte:
    tested), which spares building the message on every step of the native transport."""

    def __init__(self, uids: list[int], action_shape: tuple[int, ...]) -> None:
        self.uids = list(uids)
        packed = b"".join(_varint(u) for u in self.uids)
        self._tail = (b"\x12" + _varint(len(packed)) + packed) if self.uids else b""
        dims = b"".join(_varint(d) for d in action_shape)
        self._shape = b"\x7a" + _varint(len(dims)) + dims if action_shape else b""

    def request_bytes(self, action: np.ndarray | None) -> bytes:
        body = b""
        if action is not None:
            data = np.ascontiguousarray(action, "<f4").tobytes()
            floats = b"\x0a" + _varint(len(data)) + data
            tensor = b"\x0a" + _varint(len(floats)) + floats + self._shape
            entry = b"\x08\x01\x12" + _varint(len(tensor)) + tensor
            body = b"\x0a" + _varint(len(entry)) + entry
        step = body + self._tail
        return b"\x1a" + _varint(len(step)) + step


def scalar(t: Any) -> Any:
    """The one value of a scalar float64, bool or uint64 tensor."""
    kind = t.WhichOneof("payload")
    return getattr(t, kind).array[0]


def pack_f32(a: np.ndarray) -> Any:
    """A float32 array as a tensor, its payload built from the array's bytes."""
    data = np.ascontiguousarray(a, "<f4").tobytes()
    floats = dm_env_rpc_pb2.Tensor.FloatArray.FromString(b"\x0a" + _varint(len(data)) + data)
    return dm_env_rpc_pb2.Tensor(floats=floats, shape=list(a.shape))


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
