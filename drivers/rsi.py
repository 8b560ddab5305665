"""The RSI endpoint: a UDP socket the robot sends to every IPO cycle.

The robot is the clock.  ``datagram_received`` answers each packet synchronously, so nothing else
on the event loop can sit between a packet and its answer: it parses and checks the packet, then
sends the reply prepared before it arrived if one fits (``prepared``, a :class:`PreparedReplies`),
or else computes it now (the handler) and sends that.  Bookkeeping runs after the send.  A packet
of the fast shape (rsi_protocol.fast_head) is checked whole before a prepared reply goes out, but
only its IPOC and Delay are read then; its 24 numbers are read after the send.

One answer per robot packet: a datagram from the robot's address whose IPOC can be read is
answered exactly once, malformed or not (a bad one with the "stay still" correction).  A datagram
with no readable IPOC is counted (``no_ipoc``) and not answered: the robot matches replies to its
cycles by IPOC, and a reply it did not ask for (IPOC 0, or a guess) could sit in its receive queue
and be taken as the next cycle's answer.  Datagrams from any other address are counted and ignored.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self

from rtctl.drivers.rsi_protocol import (
    CART,
    JOINT,
    FastHead,
    ReplyBuilder,
    RobotPacket,
    extract_ipoc,
    fast_head,
    fast_packet,
    parse_full,
)
from rtctl.errors import ProtocolError, RobotLinkError

log = logging.getLogger(__name__)

CycleHandler = Callable[[RobotPacket, int], tuple[float, ...]]
SafeReply = Callable[[], tuple[float, ...]]


class PreparedReplies(Protocol):
    """Replies made before their packet arrives (the runtime's rtctl/runtime/prepared.py)."""

    def take(self, ipoc: int, delay: int | None, t_rx_ns: int) -> bytes | None:
        """The reply for the packet with this IPOC and Delay, if one was prepared and still fits
        it.  The rest of the packet is read after the reply is sent, and given to ``committed``."""
        ...

    def committed(self, pkt: RobotPacket, t_rx_ns: int) -> None:
        """The reply from ``take`` was sent: the packet's bookkeeping."""
        ...


@dataclass(slots=True)
class LinkCounters:
    received: int = 0
    replied: int = 0
    foreign: int = 0  # datagrams from an address that is not the robot's
    malformed: int = 0  # failed to parse (answered with hold when the IPOC is readable)
    no_ipoc: int = 0  # malformed with no readable IPOC: counted, not answered
    oversized: int = 0
    handler_errors: int = 0
    last_reply_ns: int = 0  # processing time of the last cycle (rx → sendto)
    max_reply_ns: int = 0


def _whole(pkt: RobotPacket | None, head: FastHead | None) -> RobotPacket:
    """The packet parsed in full, or the rest of one whose head the hot path read."""
    if pkt is not None:
        return pkt
    assert head is not None
    return fast_packet(head)


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: RsiLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        self.link._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        log.warning("RSI socket error: %s", exc)


class RsiLink:
    """``async with RsiLink(cfg, handler, safe_reply) as link:`` binds; leaving closes."""

    def __init__(
        self,
        host: str,
        port: int,
        robot_address: str,
        handler: CycleHandler,
        safe_reply: SafeReply,
        builder: ReplyBuilder,
        max_datagram_bytes: int = 2048,
        on_reply: Callable[[int, int, int], None] | None = None,
    ) -> None:
        self.host, self.port, self.robot_address = host, port, robot_address
        self.handler = handler
        self.safe_reply = safe_reply
        self.builder = builder
        self.max_datagram_bytes = max_datagram_bytes
        self.on_reply = on_reply  # (ipoc, t_rx_ns, t_tx_ns), e.g. to stamp the recording
        self.after_reply: Callable[[], None] | None = None
        self.prepared: PreparedReplies | None = None
        self.counters = LinkCounters()
        self._transport: asyncio.DatagramTransport | None = None
        self._rehearsal = b""  # a packet of the robot's, of the fast shape, for rehearse()
        self._last_log_s: dict[str, float] = {}
        self.log_clock: Callable[[], float] = time.monotonic  # paces the warnings; tests inject one

    @property
    def bound_port(self) -> int:
        assert self._transport is not None
        return int(self._transport.get_extra_info("sockname")[1])

    def _warn(self, kind: str, msg: str, *args: object) -> None:
        # Rate-limited per kind, at most one line a second each: a flood of bad packets must not
        # turn into a flood of log lines in the cycle, nor one kind hide another.
        now = self.log_clock()
        if now - self._last_log_s.get(kind, -1e9) > 1.0:
            self._last_log_s[kind] = now
            log.warning(msg + " (counters: %s)", *args, self.counters)

    def _on_datagram(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        t_rx = time.monotonic_ns()
        c = self.counters
        if addr[0] != self.robot_address:
            c.foreign += 1
            self._warn("foreign", "ignored datagram from %s (not the robot %s)", addr[0], self.robot_address)
            return
        c.received += 1
        pkt: RobotPacket | None = None
        try:
            if len(data) > self.max_datagram_bytes:
                c.oversized += 1
                raise ProtocolError(f"datagram of {len(data)} bytes exceeds {self.max_datagram_bytes}")
            # The fast shape is checked whole here, but its 24 numbers are read after the send.
            head = fast_head(data)
            if head is None:
                pkt = parse_full(data)
            elif not self._rehearsal:
                self._rehearsal = data  # the first the check accepted: rehearse() cannot raise on it
        except Exception as exc:  # ProtocolError by contract; anything else is a parser bug, and
            # raising out of datagram_received would leave the robot's cycle unanswered.
            c.malformed += 1
            what = "" if isinstance(exc, ProtocolError) else f"parser bug, {type(exc).__name__}: "
            ipoc = extract_ipoc(data)
            if ipoc is None:
                c.no_ipoc += 1
                self._warn("no_ipoc", "RSI datagram without a readable IPOC not answered: %s%s", what, exc)
                return
            self._warn("malformed", "malformed RSI packet answered with hold: %s%s", what, exc)
            self._send(self.builder.build(ipoc, self.safe_reply()), addr, ipoc, t_rx)
            return
        delay: int | None
        if head is not None:
            ipoc, delay = head[0], head[1]
        else:
            assert pkt is not None
            ipoc, delay = pkt.ipoc, pkt.delay
        prep = self.prepared
        if prep is not None:
            try:
                reply = prep.take(ipoc, delay, t_rx)
            except Exception:  # a bug there: the reply is computed now, as without preparation
                c.handler_errors += 1
                log.exception("prepared reply failed; computing this one on arrival")
                reply = None
            if reply is not None:
                assert self._transport is not None
                self._transport.sendto(reply, addr)
                t_tx = time.monotonic_ns()
                try:
                    prep.committed(_whole(pkt, head), t_rx)
                except Exception:
                    c.handler_errors += 1
                    log.exception("bookkeeping after a prepared reply failed")
                self._sent(ipoc, t_rx, t_tx)
                return
        try:
            corr = self.handler(_whole(pkt, head), t_rx)
        except Exception:  # a bug in the cycle must still leave the robot answered and still
            c.handler_errors += 1
            log.exception("control cycle failed; answering with hold")
            corr = self.safe_reply()
        self._send(self.builder.build(ipoc, corr), addr, ipoc, t_rx)

    def rehearse(self) -> None:
        """Run the check the next packet will meet on one the robot sent, and throw the result away.

        Between packets the machine runs other work (on a VM, other guests), which evicts the
        check's code and data from the CPU's caches; the next packet would then pay for bringing
        them back before its reply goes out.  The preparer calls this once its reply is ready, a
        millisecond or so before the packet is due.  One packet is kept, the first the check
        accepted: the check's path depends on the shape, the same every cycle, not on the numbers
        (and keeping each new one would keep a datagram a cycle longer than the cycle needs: a
        disk-full HIL test saw the allocator grow the heap by 132 kB when it did).
        """
        if self._rehearsal:
            fast_head(self._rehearsal)

    def _send(self, reply: bytes, addr: tuple[str | object, ...], ipoc: int, t_rx: int) -> None:
        assert self._transport is not None
        self._transport.sendto(reply, addr)
        self._sent(ipoc, t_rx, time.monotonic_ns())

    def _sent(self, ipoc: int, t_rx: int, t_tx: int) -> None:
        c = self.counters
        c.replied += 1
        c.last_reply_ns = t_tx - t_rx
        c.max_reply_ns = max(c.max_reply_ns, c.last_reply_ns)
        if self.on_reply is not None:
            self.on_reply(ipoc, t_rx, t_tx)
        if self.after_reply is not None:
            self.after_reply()  # deferred work (estimator updates), now that the robot has its answer

    async def __aenter__(self) -> Self:
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=(self.host, self.port)
            )
        except OSError as exc:
            raise RobotLinkError(f"cannot bind RSI socket {self.host}:{self.port}: {exc}") from exc
        self._transport = transport
        log.info("RSI listening on %s:%d for robot %s", self.host, self.bound_port, self.robot_address)
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None


def builder_for(
    sentype: str,
    correction: str,
    cartesian_element: str,
    joint_element: str,
    with_stop: bool,
    digital_out: str | None,
) -> ReplyBuilder:
    """The reply builder matching the robot's RECEIVE config."""
    if correction == "joint":
        return ReplyBuilder(sentype, joint_element, JOINT, with_stop, digital_out)
    return ReplyBuilder(sentype, cartesian_element, CART, with_stop, digital_out)
