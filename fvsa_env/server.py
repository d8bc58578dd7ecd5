"""Serve FVSA worlds over dm_env_rpc: ``fvsa_env.serve(...)`` and ``fvsa-env serve``.

The server is the engine's own (Rust, tonic): it steps every world outside the GIL on
threads of its own, so a Python process that starts it keeps running. Clients:
:mod:`fvsa_env.remote` (Gymnasium, vector, PettingZoo), ``dm_env_rpc.v1.dm_env_adaptor``
(dm_env), or any dm_env_rpc client in any language. The world settings, tensors and specs
are documented in docs/serve.md.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from . import _core

#: The server's defaults (docs/serve.md has the table).
DEFAULTS: dict[str, Any] = {
    "host": "127.0.0.1",
    "port": 50051,
    "max_worlds": 64,
    "threads": 0,
    "max_envs": 65536,
    "max_message_mb": 256,
    "idle_timeout": 600.0,
}


def _pem(value: str | bytes | Path | None, name: str) -> bytes | None:
    if value is None or isinstance(value, bytes):
        return value
    path = Path(value)
    if not path.is_file():
        raise FileNotFoundError(f"{name}: no such file: {str(path)!r}")
    return path.read_bytes()


class ServerHandle:
    """A running server: ``address`` ("host:port"), ``port``, ``worlds()`` (alive now),
    ``running``, ``stop()`` (closes every stream with UNAVAILABLE after the request it is
    serving, then waits for the connections to end). A context manager: leaving the block
    stops it."""

    def __init__(self, core: Any) -> None:
        self._core = core

    @property
    def address(self) -> str:
        return str(self._core.address)

    @property
    def port(self) -> int:
        return int(self._core.port)

    @property
    def running(self) -> bool:
        return bool(self._core.running)

    def worlds(self) -> int:
        return int(self._core.worlds())

    def stop(self) -> None:
        self._core.stop()

    def __enter__(self) -> ServerHandle:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        return f"<fvsa_env server {self.address} {state}>"


def serve(
    host: str = DEFAULTS["host"],
    port: int = DEFAULTS["port"],
    *,
    max_worlds: int = DEFAULTS["max_worlds"],
    threads: int = DEFAULTS["threads"],
    max_envs: int = DEFAULTS["max_envs"],
    max_message_mb: int = DEFAULTS["max_message_mb"],
    idle_timeout: float = DEFAULTS["idle_timeout"],
    token: str | None = None,
    tls_cert: str | bytes | Path | None = None,
    tls_key: str | bytes | Path | None = None,
) -> ServerHandle:
    """Start an environment server and return its handle (it serves in the background).

    ``host``/``port``: where to listen (loopback by default; port 0 picks a free one, read
    it from ``.address``). Any other address than a loopback one needs ``token``, which
    every stream must then send as ``authorization: Bearer <token>`` (else
    UNAUTHENTICATED). ``tls_cert``/``tls_key``: PEM certificate chain and key (paths or
    bytes) to serve TLS. Limits: ``max_worlds`` alive at once, ``max_envs`` per world,
    ``max_message_mb`` per message, ``idle_timeout`` seconds of silence after which a
    stream is closed and its worlds freed. ``threads``: threads each vector world steps
    with (0 = every core).
    """
    for name, v in (
        ("max_worlds", max_worlds),
        ("max_envs", max_envs),
        ("max_message_mb", max_message_mb),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{name}: must be an int >= 1, got {v!r}")
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"port: must be an int in [0, 65535], got {port!r}")
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"threads: must be an int >= 0, got {threads!r}")
    core = _core.Server(
        host=host,
        port=port,
        max_worlds=max_worlds,
        threads=threads,
        max_envs=max_envs,
        max_message_mb=max_message_mb,
        idle_timeout=float(idle_timeout),
        token=token,
        tls_cert=_pem(tls_cert, "tls_cert"),
        tls_key=_pem(tls_key, "tls_key"),
    )
    return ServerHandle(core)


# -- the command line: fvsa-env serve ----------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``fvsa-env serve``."""
    d = DEFAULTS
    p.add_argument(
        "--host",
        default=d["host"],
        help="address to listen on (default %(default)s; any non-loopback address needs --token)",
    )
    p.add_argument(
        "--port", type=int, default=d["port"], help="port (default %(default)s; 0 = any free port)"
    )
    p.add_argument(
        "--max-worlds",
        type=int,
        default=d["max_worlds"],
        help="worlds alive at once (default %(default)s)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=d["threads"],
        help="threads each vector world steps with (default 0 = every core)",
    )
    p.add_argument(
        "--max-envs",
        type=int,
        default=d["max_envs"],
        help="environments per world (default %(default)s)",
    )
    p.add_argument(
        "--max-message-mb",
        type=int,
        default=d["max_message_mb"],
        help="largest message in MiB (default %(default)s)",
    )
    p.add_argument(
        "--idle-timeout",
        type=float,
        default=d["idle_timeout"],
        help="seconds of silence after which a stream is closed and its worlds freed (default %(default)s)",
    )
    p.add_argument(
        "--token",
        default=None,
        help="shared secret every client must send (or set FVSA_SERVE_TOKEN)",
    )
    p.add_argument(
        "--tls-cert", default=None, help="PEM certificate chain: serve TLS (with --tls-key)"
    )
    p.add_argument("--tls-key", default=None, help="PEM private key of --tls-cert")


def run(args: argparse.Namespace) -> int:
    """Serve until Ctrl-C or SIGTERM, then stop cleanly."""
    import os

    token = args.token or os.environ.get("FVSA_SERVE_TOKEN") or None
    handle = serve(
        args.host,
        args.port,
        max_worlds=args.max_worlds,
        threads=args.threads,
        max_envs=args.max_envs,
        max_message_mb=args.max_message_mb,
        idle_timeout=args.idle_timeout,
        token=token,
        tls_cert=args.tls_cert,
        tls_key=args.tls_key,
    )
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    tls = " (TLS)" if args.tls_cert else ""
    auth = ", token required" if token else ""
    print(f"fvsa-env: serving dm_env_rpc on {handle.address}{tls}{auth}; Ctrl-C stops", flush=True)
    try:
        while not stop.wait(0.2):
            if not handle.running:
                print("fvsa-env: the server stopped by itself", file=sys.stderr)
                return 1
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        handle.stop()
    print("fvsa-env: stopped", flush=True)
    return 0
