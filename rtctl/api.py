"""Control API: JSON lines over a Unix socket, for operators, the TUI and tools.

Requests ``{"cmd": "start"}``; replies ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``.
A command refused for safety (arm, start, resume, ...) also says why in a word,
``"code"`` (rtctl.runtime.safety.Refusal: ``"tracker_stale"``, ``"robot_not_connected"``, ...): a client
decides what to do about a refusal from that, not from the message's words.
Commands: status, load (``{"path": FILE}``), arm, start, hold, resume, stop, ack, and pair
(``{"stay": false}``: a frame-calibration pair, rtctl/runtime/capture.py).  The socket is
created with mode 0660: only its owner and group may command the robot (the systemd unit runs
the daemon as user ``rtctl``; operators are in group ``rtctl``).  No request is ever evaluated or
passed to a shell; unknown commands are refused by name.

Every request is bounded (``[api]`` in rtctl/runtime/config.py): a line longer than
``max_request_bytes`` is answered "request too long" and the connection closed, without the line
ever being held whole; a line that has not arrived whole ``request_timeout_s`` after the
connection (or the previous reply), or a reply the client does not take within as long, ends the
connection; at most ``max_clients`` connections are served at once.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
from collections.abc import Awaitable, Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Self

log = logging.getLogger(__name__)

MAX_REQUEST_BYTES = 64 * 1024  # defaults of the [api] keys of the same names
REQUEST_TIMEOUT_S = 5.0
MAX_CLIENTS = 16
Handler = Callable[[dict[str, Any]], Awaitable[dict[str, Any]]]


# The shipped unit's socket: RuntimeDirectory=rtctl (systemd/rtctl.service) and [api] socket.
SERVICE_SOCKET = Path("/run/rtctl/rtctl.sock")
USER_SOCKET_DIR = Path("/tmp")  # a daemon run by hand: rtctl-<uid>.sock there


def default_socket_path() -> Path:
    """The daemon's own socket: $RTCTL_SOCKET, else systemd's $RUNTIME_DIRECTORY, else a per-user
    file in /tmp (a daemon run by hand)."""
    if os.environ.get("RTCTL_SOCKET"):
        return Path(os.environ["RTCTL_SOCKET"])
    if os.environ.get("RUNTIME_DIRECTORY"):
        return Path(os.environ["RUNTIME_DIRECTORY"].split(":")[0]) / "rtctl.sock"
    return USER_SOCKET_DIR / f"rtctl-{os.getuid()}.sock"


def client_socket_paths(environ: Mapping[str, str] | None = None, uid: int | None = None) -> tuple[Path, ...]:
    """Where a client (``rtctl status``, the TUI) looks for a daemon, in order.

    $RTCTL_SOCKET alone when set; else the daemon's own default (:func:`default_socket_path`: a
    daemon the same user runs by hand), then the service's :data:`SERVICE_SOCKET`.

    >>> client_socket_paths({}, 1000)
    (PosixPath('/tmp/rtctl-1000.sock'), PosixPath('/run/rtctl/rtctl.sock'))
    >>> client_socket_paths({"RTCTL_SOCKET": "/srv/r.sock"}, 1000)
    (PosixPath('/srv/r.sock'),)
    """
    env = os.environ if environ is None else environ
    if env.get("RTCTL_SOCKET"):
        return (Path(env["RTCTL_SOCKET"]),)
    out = [Path(d) / "rtctl.sock" for d in env.get("RUNTIME_DIRECTORY", "").split(":")[:1] if d]
    out.append(USER_SOCKET_DIR / f"rtctl-{os.getuid() if uid is None else uid}.sock")
    if SERVICE_SOCKET not in out:
        out.append(SERVICE_SOCKET)
    return tuple(out)


def unreachable_message(tried: Sequence[tuple[Path, str]]) -> str:
    """One line naming every socket looked at and why each did not answer."""
    return "cannot reach the daemon: " + "; ".join(f"{p}: {why}" for p, why in tried)


def connect_error(exc: OSError) -> str:
    """Why a ``connect`` failed, in an operator's words."""
    if isinstance(exc, FileNotFoundError):
        return "no socket"
    if isinstance(exc, ConnectionRefusedError):
        return "connection refused (daemon not running)"
    if isinstance(exc, PermissionError):
        return "permission denied (are you in group rtctl?)"
    return f"{type(exc).__name__}: {exc}"


class ApiServer:
    def __init__(
        self,
        path: Path,
        handle: Handler,
        mode: int = 0o660,
        *,
        max_request_bytes: int = MAX_REQUEST_BYTES,
        request_timeout_s: float = REQUEST_TIMEOUT_S,
        max_clients: int = MAX_CLIENTS,
    ) -> None:
        self.path = path
        self.handle = handle
        self.mode = mode
        self.max_request_bytes = max_request_bytes
        self.request_timeout_s = request_timeout_s
        self.max_clients = max_clients
        self.clients = 0  # connections being served now
        self.timed_out = 0  # connections hung up on for a request or a reply not done in time
        self.too_long = 0  # requests refused for their length
        self._server: asyncio.AbstractServer | None = None

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self.clients >= self.max_clients:
            writer.write(b'{"ok": false, "error": "busy: too many connections"}\n')
            writer.close()
            return
        self.clients += 1
        try:
            while True:
                try:
                    async with asyncio.timeout(self.request_timeout_s):
                        line = await reader.readuntil(b"\n")
                except asyncio.IncompleteReadError:
                    break
                except asyncio.LimitOverrunError:
                    self.too_long += 1
                    writer.write(b'{"ok": false, "error": "request too long"}\n')
                    break
                except TimeoutError:
                    self.timed_out += 1
                    log.info("control API: request incomplete after %g s; hung up", self.request_timeout_s)
                    break
                try:
                    req = json.loads(line)
                    if not isinstance(req, dict):
                        raise ValueError("request must be a JSON object")
                    reply = await self.handle(req)
                except (ValueError, TypeError) as exc:
                    reply = {"ok": False, "error": f"bad request: {exc}"}
                writer.write((json.dumps(reply) + "\n").encode())
                try:
                    async with asyncio.timeout(self.request_timeout_s):
                        await writer.drain()
                except TimeoutError:
                    self.timed_out += 1
                    break
        except ConnectionError:
            pass
        finally:
            self.clients -= 1
            writer.close()

    async def __aenter__(self) -> Self:
        if self.path.exists() or self.path.is_symlink():
            self.path.unlink()  # a stale socket of a previous run
        self.path.parent.mkdir(parents=True, exist_ok=True)
        old = os.umask(0o117)  # the socket is born 0660, never briefly world-writable
        try:
            self._server = await asyncio.start_unix_server(
                self._client, path=str(self.path), limit=self.max_request_bytes
            )
        finally:
            os.umask(old)
        os.chmod(self.path, self.mode)
        log.info("control API on %s", self.path)
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass


class DaemonUnreachable(OSError):
    """No socket tried answered the connect; the message names each and why."""

    def __init__(self, tried: Sequence[tuple[Path, str]]) -> None:
        super().__init__(unreachable_message(tried))
        self.tried = tuple(tried)


async def open_first(
    socket_paths: Sequence[Path], timeout_s: float
) -> tuple[Path, asyncio.StreamReader, asyncio.StreamWriter]:
    """A connection to the first of ``socket_paths`` that takes one; DaemonUnreachable naming each else."""
    tried: list[tuple[Path, str]] = []
    for path in socket_paths:
        try:
            reader, writer = await asyncio.wait_for(asyncio.open_unix_connection(str(path)), timeout_s)
        except TimeoutError:
            tried.append((path, f"no connection within {timeout_s:g} s"))
        except OSError as exc:
            tried.append((path, connect_error(exc)))
        else:
            return path, reader, writer
    raise DaemonUnreachable(tried)


async def call_first(
    socket_paths: Sequence[Path], cmd: str, /, timeout_s: float = 5.0, **args: Any
) -> tuple[Path, dict[str, Any]]:
    """Client: :func:`call` on the first of ``socket_paths`` that takes the connection.

    Only a failed ``connect`` moves on to the next: a request once delivered is never sent twice
    (``start`` to two daemons).  Unreachable names every socket tried when none connects.
    """
    path, reader, writer = await open_first(socket_paths, timeout_s)
    return path, await _exchange(reader, writer, cmd, timeout_s, args)


async def _exchange(
    reader: asyncio.StreamReader,
    writer: asyncio.StreamWriter,
    cmd: str,
    timeout_s: float,
    args: dict[str, Any],
) -> dict[str, Any]:
    try:
        writer.write((json.dumps({"cmd": cmd, **args}) + "\n").encode())
        await writer.drain()
        line = await asyncio.wait_for(reader.readline(), timeout_s)
    finally:
        writer.close()
    out: dict[str, Any] = json.loads(line)
    return out


async def call(socket_path: Path, cmd: str, /, timeout_s: float = 5.0, **args: Any) -> dict[str, Any]:
    """Client: one request to a running daemon (``args`` become fields of the request)."""
    reader, writer = await asyncio.wait_for(asyncio.open_unix_connection(str(socket_path)), timeout_s)
    return await _exchange(reader, writer, cmd, timeout_s, args)
