"""The emulators' control port: JSON lines over TCP on loopback, for tests and benchmarks.

One request per line, ``{"cmd": "stats"}``, one JSON reply per line.  Handlers are plain
functions ``dict → dict``; an unknown command or a handler error comes back as
``{"error": "..."}``, never a dead server.  This port is a test-bench facility: it binds to
127.0.0.1 only and is not part of any real device's interface.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import socketserver
import threading
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

Handler = Callable[[dict[str, Any]], dict[str, Any]]
CONTROL_PRIORITY = 1  # SCHED_FIFO's lowest: below the robot's clock and the tracker stream


def _below_the_devices() -> None:
    """The calling thread (the port's, or one request's) at SCHED_FIFO 1 when the emulator runs
    real time, else left as it is.

    Threads inherit the emulator's priority.  A request that computes for tens of milliseconds
    (``stats`` over a 10-minute run's latencies: 40 ms; ``latencies``: 200 ms) at the tracker
    stream's priority kept its loop off the CPU for as long, since at equal SCHED_FIFO priority
    a woken thread does not preempt the running one: the daemon saw tracker samples 20-35 ms old
    and held the robot.  The control port is the bench's, not a device's: it must never delay
    one.  Below them, it is still above every ordinary process, so a request that holds the GIL
    when a device's thread wakes gets its CPU back at once to hand the GIL over.
    """
    try:
        real_time = os.sched_getscheduler(0) == os.SCHED_FIFO
        if real_time and os.sched_getparam(0).sched_priority > CONTROL_PRIORITY:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(CONTROL_PRIORITY))
    except OSError as exc:  # not expected: lowering one's own priority is always allowed
        log.warning("the control port stays at the emulator's priority (%s)", exc)


class ControlServer:
    def __init__(self, handlers: dict[str, Handler], port: int = 0) -> None:
        self.handlers = handlers
        outer = self

        class _H(socketserver.StreamRequestHandler):
            def handle(self) -> None:
                for raw in self.rfile:
                    reply = outer._dispatch(raw)
                    self.wfile.write((json.dumps(reply) + "\n").encode())

        class _S(socketserver.ThreadingTCPServer):
            allow_reuse_address = True
            daemon_threads = True

        self._server = _S(("127.0.0.1", port), _H)
        self.port = int(self._server.server_address[1])
        self._thread = threading.Thread(target=self._serve, name="sim-control", daemon=True)

    def _serve(self) -> None:
        _below_the_devices()  # each request's thread (ThreadingTCPServer) starts here and inherits it
        self._server.serve_forever()

    def _dispatch(self, raw: bytes) -> dict[str, Any]:
        try:
            req = json.loads(raw)
            if not isinstance(req, dict):
                return {"error": "request must be a JSON object"}
            fn = self.handlers.get(str(req.get("cmd")))
            if fn is None:
                return {"error": f"unknown cmd {req.get('cmd')!r}; known: {sorted(self.handlers)}"}
            return fn(req)
        except Exception as exc:  # the bench must survive a bad request
            log.warning("control request failed: %s", exc)
            return {"error": f"{type(exc).__name__}: {exc}"}

    def __enter__(self) -> ControlServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._server.shutdown()
        self._server.server_close()


def request(port: int, cmd: str, timeout_s: float = 5.0, **args: Any) -> dict[str, Any]:
    """One request to a control port (client side, used by tests and the bench)."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as s:
        s.sendall((json.dumps({"cmd": cmd, **args}) + "\n").encode())
        buf = b""
        while not buf.endswith(b"\n"):
            chunk = s.recv(65536)
            if not chunk:
                break
            buf += chunk
    out: dict[str, Any] = json.loads(buf)
    return out
