"""Leica AT960 over the rtctl line protocol (docs/tracker-protocol.md), as a :class:`Tracker`.

::

    async with AT960Tracker(AT960Config(port=29960)) as tracker:
        sample = tracker.latest()          # newest sample or None; never blocks
        if sample and sample.status.usable and sample.age_s() < 0.005: ...

Written against the protocol document, not the simulator. Parsing runs in ``data_received`` on the
event loop (1000 lines/s), so it is a split and ten number conversions per line; no regex, no
per-line logging. When the server goes away (or goes silent for ``silence_timeout_s``) the link is
marked disconnected at once, so the control loop sees the newest sample's age grow, and the link's
supervisor (drivers/link.py) reconnects with backoff.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass

from rtctl.configcheck import Rule, backoff, port, positive
from rtctl.drivers.link import Backoff, LogThrottle
from rtctl.drivers.tracker import Tracker, TrackerSample
from rtctl.drivers.tracker_checks import sample_or_reason
from rtctl.errors import ProtocolError, TrackerError

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 1
DEFAULT_PORT = 29960  # docs/tracker-protocol.md; the simulator's default too
MAX_LINE_BYTES = 256


@dataclass(frozen=True, slots=True)
class AT960Config:
    """AT960 link (the ``[tracker.at960]`` section). Defaults reach the simulator on loopback."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    connect_timeout_s: float = 2.0  # TCP connect + hello line, at start and per reconnect attempt
    silence_timeout_s: float = 1.0  # connected but no bytes this long: treat the link as dead
    reconnect_min_s: float = 0.05  # first backoff; doubles per failed attempt
    reconnect_max_s: float = 2.0

    def check(self) -> list[Rule]:
        """The section's rules (rtctl/configcheck.py); the daemon checks them at start."""
        return [
            port("port"),
            *positive("connect_timeout_s", "silence_timeout_s"),
            *backoff(self.reconnect_min_s),
        ]


def parse_sample_line(line: bytes, t_rx_mono_s: float) -> TrackerSample | str:
    """One ``S`` line (without newline) → sample, or a short reason it is malformed.

    >>> parse_sample_line(b"S 7 1000 1.5 2 3 1 0 0 0 4", 0.0).status
    <TrackerStatus.SPEED_WARNING: 4>
    >>> parse_sample_line(b"S 7 1000 1.5 2 inf 1 0 0 0 0", 0.0)
    'non-finite value'
    """
    f = line.split()
    if len(f) != 11 or f[0] != b"S":
        return f"expected 11 fields starting with S, got {len(f)}"
    try:
        seq, t_us, status = int(f[1]), int(f[2]), int(f[10])
        t_s = t_us * 1e-6  # an int beyond ~1e308 does not fit a float: OverflowError
        x, y, z = float(f[3]), float(f[4]), float(f[5])
        qw, qx, qy, qz = float(f[6]), float(f[7]), float(f[8]), float(f[9])
    except ValueError:
        return "non-numeric field"
    except OverflowError:
        return "t_us out of range"
    return sample_or_reason(seq, t_s, x, y, z, qw, qx, qy, qz, status, t_rx_mono_s)


class _Stream(asyncio.Protocol):
    """One TCP connection: hello first, then sample lines."""

    def __init__(self, tracker: AT960Tracker) -> None:
        self._tracker = tracker
        self._buf = b""
        self._discarding = False  # inside an over-long line: drop bytes up to the next newline
        self.transport: asyncio.Transport | None = None
        loop = asyncio.get_running_loop()
        self.hello: asyncio.Future[tuple[int, str]] = loop.create_future()
        self.lost: asyncio.Future[None] = loop.create_future()
        self.last_rx_mono_s = time.monotonic()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self.transport = transport

    def connection_lost(self, exc: Exception | None) -> None:
        # Marked here, in the transport's callback, so the very next RSI cycle holds.
        self._tracker.connected = False
        if not self.hello.done():
            self.hello.set_exception(ConnectionError(f"closed before the hello line ({exc})"))
        if not self.lost.done():
            self.lost.set_result(None)

    def abort(self) -> None:
        if self.transport is not None:
            self.transport.abort()

    def data_received(self, data: bytes) -> None:
        now = time.monotonic()
        self.last_rx_mono_s = now
        lines = (self._buf + data).split(b"\n")
        self._buf = lines.pop()
        if self._discarding and lines:
            lines.pop(0)  # the tail of the over-long line
            self._discarding = False
        t = self._tracker
        if len(self._buf) > MAX_LINE_BYTES:
            self._buf = b""
            if not self._discarding:
                self._discarding = True
                t._malformed(f"line longer than {MAX_LINE_BYTES} bytes")
        for line in lines:
            # The limit holds however the line arrived: above for one still in pieces, here for
            # one that came whole in one read (it includes the newline, hence >=).
            if len(line) >= MAX_LINE_BYTES:
                t._malformed(f"line longer than {MAX_LINE_BYTES} bytes", line)
                continue
            if not self.hello.done():
                self._on_hello(line)
                continue
            try:
                result = parse_sample_line(line, now)
            except Exception as exc:  # it returns a reason by contract; raising out of
                # data_received would make asyncio drop the link for one bad line.
                result = f"parser bug, {type(exc).__name__}: {exc}"
            if isinstance(result, str):
                t._malformed(result, line)
            else:
                t._publish(result)

    def _on_hello(self, line: bytes) -> None:
        f = line.split()
        try:
            if len(f) != 4 or f[0] != b"H":
                raise ProtocolError(f"first line is not a hello: {line[:80]!r}")
            version, rate_hz = int(f[1]), int(f[2])
        except ValueError:
            self.hello.set_exception(ProtocolError(f"hello line has non-numeric fields: {line[:80]!r}"))
        except ProtocolError as exc:
            self.hello.set_exception(exc)
        else:
            if version != PROTOCOL_VERSION:
                self.hello.set_exception(
                    ProtocolError(f"server speaks protocol version {version}; this driver speaks 1")
                )
            else:
                self.hello.set_result((rate_hz, f[3].decode("ascii", "replace")))
        if self.hello.exception() is not None:
            self.abort()


class AT960Tracker(Tracker):
    """AT960 (or anything speaking docs/tracker-protocol.md) as a tracker backend."""

    link_errors = (TrackerError, ProtocolError, OSError, TimeoutError)

    def __init__(self, config: AT960Config | None = None) -> None:
        cfg = self.config = config or AT960Config()
        super().__init__(f"AT960 at {cfg.host}:{cfg.port}", Backoff(cfg.reconnect_min_s, cfg.reconnect_max_s))
        self.rate_hz: int | None = None  # from the hello line
        self.device_name: str | None = None
        self._throttle = LogThrottle(log)

    def _malformed(self, reason: str, line: bytes = b"") -> None:
        self.counters.malformed += 1
        self._throttle.warning("%s: malformed line skipped (%s): %r", self.what, reason, line[:80])

    async def _session(self) -> None:
        cfg = self.config
        stream = _Stream(self)
        try:
            try:
                async with asyncio.timeout(cfg.connect_timeout_s):
                    await asyncio.get_running_loop().create_connection(lambda: stream, cfg.host, cfg.port)
                    self.rate_hz, self.device_name = await stream.hello
            except TimeoutError:
                raise TrackerError(f"no connection and hello within {cfg.connect_timeout_s} s") from None
            except OSError as exc:
                raise TrackerError(f"cannot connect: {exc}") from exc
            self._up(f"{self.device_name}, {self.rate_hz} Hz")
            # The transport's callback marks the loss at once; this only notices it, or silence.
            poll_s = min(0.1, cfg.silence_timeout_s / 4)
            while not stream.lost.done():
                await asyncio.wait({stream.lost}, timeout=poll_s)
                if time.monotonic() - stream.last_rx_mono_s > cfg.silence_timeout_s:
                    raise TrackerError(f"silent for {cfg.silence_timeout_s} s")
            raise TrackerError("connection lost")
        finally:
            stream.abort()
            if stream.hello.done() and not stream.hello.cancelled():
                stream.hello.exception()  # retrieved: the error raised above says it
