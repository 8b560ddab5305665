"""Where the TUI gets its status and sends its commands: the daemon's control API, or a fake.

The TUI only needs one coroutine, ``call(cmd, timeout_s, **args) -> reply``, so tests and
snapshots swap the transport (bleak-style facade) instead of the app growing ``if test:``.
Every failure to talk to the daemon comes out as :class:`Unreachable` with a one-line reason,
so the app has exactly one exception to turn into its "DAEMON UNREACHABLE" banner.
"""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any, Protocol

from rtctl.api import DaemonUnreachable, open_first


class Unreachable(Exception):
    """The daemon did not answer (no socket, refused, timed out, hung up, garbage)."""


class NoReply(Unreachable):
    """The request was delivered but no reply came: the daemon may have carried it out."""


class Source(Protocol):
    @property
    def label(self) -> str: ...

    async def call(self, cmd: str, timeout_s: float, **args: Any) -> dict[str, Any]: ...


class SocketSource:
    """The real daemon over its Unix socket; one short-lived connection per request.

    A fresh connection per request is what makes reconnecting automatic: a restarted daemon is
    simply found again at the next poll, and a dead one costs one refused ``connect``.  This is
    rtctl.api.call's exchange, spelled out so that "never delivered" (safe to say it failed) and
    "delivered, no reply" (it may have happened) come out as different errors.
    """

    def __init__(self, *paths: Path) -> None:
        # More than one: rtctl.api.client_socket_paths' order; the first that connects is used.
        self.paths = paths
        self.path = paths[0]  # the one that last connected

    @property
    def label(self) -> str:
        return str(self.path)

    async def call(self, cmd: str, timeout_s: float, **args: Any) -> dict[str, Any]:
        try:
            self.path, reader, writer = await open_first(self.paths, timeout_s)
        except DaemonUnreachable as exc:
            if len(exc.tried) != 1:
                raise Unreachable(str(exc)) from None  # every socket looked at, and why
            # One socket: it is in the title bar already, the banner says only why.
            path, why = exc.tried[0]
            raise Unreachable(f"no socket at {path}" if why == "no socket" else why) from None
        try:
            writer.write((json.dumps({"cmd": cmd, **args}) + "\n").encode())
            # One bound for the rest: a stopped (SIGSTOP) or wedged daemon accepts the connection
            # (the kernel does) and then never answers.
            line = await asyncio.wait_for(self._exchange(writer, reader), timeout_s)
        except TimeoutError:
            raise NoReply(f"no reply within {timeout_s:g} s") from None
        except OSError as exc:
            raise NoReply(f"connection lost: {type(exc).__name__}: {exc}") from exc
        finally:
            writer.close()
        try:
            reply = json.loads(line)
        except ValueError as exc:  # empty or garbled line: the daemon died mid-reply
            raise NoReply(f"bad reply: {exc}") from exc
        if not isinstance(reply, dict):
            raise NoReply(f"bad reply: {json.dumps(reply)[:80]}")
        return reply

    @staticmethod
    async def _exchange(writer: asyncio.StreamWriter, reader: asyncio.StreamReader) -> bytes:
        await writer.drain()
        return await reader.readline()
