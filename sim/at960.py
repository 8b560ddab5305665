"""Simulated Leica AT960: a TCP server speaking docs/tracker-protocol.md at 1 kHz.

::

    async with AT960Server(pose_source, AT960ServerConfig(port=0)) as srv:
        port = srv.port                # the bound port (port=0 picks a free one)
        srv.beam_break(0.2)            # faults, or srv.command("beam_break 0.2")

Samples are produced on an absolute schedule: sample k is measured at ``t0 + k / rate_hz``
(monotonic). asyncio timers wake up to ~1 ms late, so at each wake-up the server sends every sample
that has come due, each with its own measurement time and pose, rather than one sample per wake-up
(which would drift the rate and smear the timestamps).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass, field
from types import TracebackType
from typing import Self

from rtctl.sim.tracker_model import PoseSource, TrackerModel, TrackerNoiseConfig
from rtctl.tasks import cancel_and_wait

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
DEFAULT_PORT = 29960  # must match rtctl.drivers.at960.AT960Config.port
_MAX_CLIENT_BUFFER_BYTES = 1 << 20  # a client this far behind is not reading: drop it
_MAX_CATCH_UP_S = 1.0  # after a longer stall (suspend, debugger) skip ahead instead of bursting


@dataclass(frozen=True, slots=True)
class AT960ServerConfig:
    """Simulated tracker (the ``[sim.at960]`` section)."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT  # 0 = any free port (tests); see AT960Server.port
    rate_hz: int = 1000
    name: str = "AT960-SIM"
    seed: int = 0
    noise: TrackerNoiseConfig = field(default_factory=TrackerNoiseConfig)
    control_port: int | None = None  # if set, a line-command port (docs/tracker-protocol.md)


@dataclass(slots=True)
class ServerCounters:
    """What the server has sent (samples counts measurements, not copies per client)."""

    samples: int = 0  # sample lines produced and written to every connected client
    skipped_stall: int = 0  # samples never produced because the loop stalled > 1 s
    clients_connected: int = 0
    clients_total: int = 0
    clients_dropped_slow: int = 0
    disconnects_commanded: int = 0


class _Client(asyncio.Protocol):
    def __init__(self, server: AT960Server) -> None:
        self._server = server
        self.transport: asyncio.WriteTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.WriteTransport)
        self.transport = transport
        self._server._add_client(self)

    def data_received(self, data: bytes) -> None:
        pass  # the stream is one-way; whatever a client sends is discarded

    def connection_lost(self, exc: Exception | None) -> None:
        self._server._remove_client(self)


class _Control(asyncio.Protocol):
    """Line commands: one reply line per command line."""

    def __init__(self, server: AT960Server) -> None:
        self._server = server
        self._buf = b""
        self._transport: asyncio.WriteTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.WriteTransport)
        self._transport = transport

    def data_received(self, data: bytes) -> None:
        self._buf += data
        *lines, self._buf = self._buf.split(b"\n")
        for raw in lines:
            reply = self._server.command(raw.decode("ascii", "replace"))
            if self._transport is not None:
                self._transport.write(reply.encode() + b"\n")
        if len(self._buf) > 4096:
            self._buf = b""


class AT960Server:
    """Async context manager: listen, stream samples to every client, stop on exit."""

    def __init__(self, pose_source: PoseSource, config: AT960ServerConfig | None = None) -> None:
        self.config = config or AT960ServerConfig()
        if self.config.rate_hz <= 0:
            raise ValueError(f"rate_hz must be positive (got {self.config.rate_hz})")
        self.model = TrackerModel(pose_source, self.config.noise, self.config.seed)
        self.counters = ServerCounters()
        self._clients: set[_Client] = set()
        self._servers: list[asyncio.Server] = []
        self._tg: asyncio.TaskGroup | None = None
        self._task: asyncio.Task[None] | None = None
        self._stack = contextlib.AsyncExitStack()
        self._seq = 0
        self.port = 0
        self.control_port: int | None = None

    # -- lifetime ---------------------------------------------------------------------------------

    async def __aenter__(self) -> Self:
        loop = asyncio.get_running_loop()
        cfg = self.config
        try:
            srv = await loop.create_server(lambda: _Client(self), cfg.host, cfg.port)
            self._servers.append(srv)
            self.port = srv.sockets[0].getsockname()[1]
            if cfg.control_port is not None:
                ctl = await loop.create_server(lambda: _Control(self), cfg.host, cfg.control_port)
                self._servers.append(ctl)
                self.control_port = ctl.sockets[0].getsockname()[1]
        except OSError:
            await self._close_servers()
            raise
        self._tg = await self._stack.enter_async_context(asyncio.TaskGroup())
        self._task = self._tg.create_task(self._stream(), name=f"at960-sim-stream:{self.port}")
        log.info("simulated AT960 on %s:%d at %d Hz", cfg.host, self.port, cfg.rate_hz)
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            await cancel_and_wait(self._task)
            await self._stack.aclose()
        finally:
            self.disconnect_clients(count=False)
            await self._close_servers()

    async def _close_servers(self) -> None:
        for srv in self._servers:
            srv.close()
        for srv in self._servers:
            await srv.wait_closed()
        self._servers.clear()

    # -- clients ---------------------------------------------------------------------------------

    def _add_client(self, client: _Client) -> None:
        assert client.transport is not None
        hello = f"H {PROTOCOL_VERSION} {self.config.rate_hz} {self.config.name}\n"
        client.transport.write(hello.encode())
        self._clients.add(client)
        self.counters.clients_total += 1
        self.counters.clients_connected = len(self._clients)

    def _remove_client(self, client: _Client) -> None:
        self._clients.discard(client)
        self.counters.clients_connected = len(self._clients)

    def disconnect_clients(self, *, count: bool = True) -> None:
        """Close every client connection (they must reconnect)."""
        if count:
            self.counters.disconnects_commanded += 1
        for client in list(self._clients):
            if client.transport is not None:
                client.transport.abort()
            self._remove_client(client)

    # -- faults (durations from now) --------------------------------------------------------------

    def beam_break(self, duration_s: float) -> None:
        self.model.beam_break(duration_s, time.monotonic())

    def dropout(self, duration_s: float) -> None:
        self.model.dropout(duration_s, time.monotonic())

    def noise_burst(self, duration_s: float, sigma_mm: float) -> None:
        self.model.noise_burst(duration_s, sigma_mm, time.monotonic())

    def outliers(self, count: int, magnitude_mm: float) -> None:
        self.model.outliers(count, magnitude_mm)

    def not_ready(self, duration_s: float) -> None:
        self.model.not_ready(duration_s, time.monotonic())

    def speed_warning(self, duration_s: float) -> None:
        self.model.speed_warning(duration_s, time.monotonic())

    def invalid_6d(self, duration_s: float) -> None:
        self.model.invalid_6d(duration_s, time.monotonic())

    def command(self, line: str) -> str:
        """One text command (docs/tracker-protocol.md); returns the reply line (no newline)."""
        name = line.strip()
        if name == "disconnect":
            self.disconnect_clients()
            return "ok disconnect"
        if name == "counters":
            c, m = self.counters, self.model.counters
            return (
                f"ok samples={c.samples} dropped={m.dropped} beam_broken={m.beam_broken}"
                f" not_ready={m.not_ready} speed_warning={m.speed_warning} invalid_6d={m.invalid_6d}"
                f" outliers={m.outliers} clients={c.clients_connected} clients_total={c.clients_total}"
            )
        return self.model.command(line, time.monotonic())

    # -- the stream -------------------------------------------------------------------------------

    async def _stream(self) -> None:
        period_s = 1.0 / self.config.rate_hz
        t0 = time.monotonic()
        k = 0  # next sample index on the schedule
        while True:
            now = time.monotonic()
            due = int((now - t0) / period_s)  # last index whose measurement time has passed
            if due - k > _MAX_CATCH_UP_S / period_s:
                skipped = due - k - int(_MAX_CATCH_UP_S / period_s)
                self.counters.skipped_stall += skipped
                self._seq += skipped
                k += skipped
            lines = [self._line(t0 + i * period_s) for i in range(k, due + 1)]
            k = due + 1
            data = b"".join(line for line in lines if line is not None)
            if data:
                self._send(data)
            await asyncio.sleep(max(0.0, t0 + k * period_s - time.monotonic()))

    def _line(self, t_s: float) -> bytes | None:
        seq = self._seq
        self._seq += 1
        m = self.model.measure(t_s)
        if m is None:
            return None  # dropout: measured, not delivered; the seq gap tells the client
        self.counters.samples += 1
        (x, y, z), (qw, qx, qy, qz) = m.position_mm, m.quat_wxyz
        return (
            f"S {seq} {round(t_s * 1e6)} {x:.4f} {y:.4f} {z:.4f} "
            f"{qw:.9f} {qx:.9f} {qy:.9f} {qz:.9f} {m.status}\n"
        ).encode()

    def _send(self, data: bytes) -> None:
        for client in list(self._clients):
            tr = client.transport
            if tr is None or tr.is_closing():
                continue
            if tr.get_write_buffer_size() > _MAX_CLIENT_BUFFER_BYTES:
                log.warning("AT960 sim: dropping a client that does not read")
                self.counters.clients_dropped_slow += 1
                tr.abort()
                self._remove_client(client)
                continue
            tr.write(data)
