"""The RSI endpoint: a UDP socket the robot sends to every IPO cycle.

The robot is the clock.  ``datagram_received`` answers each packet synchronously, so nothing else
on the event loop can sit between a packet and its answer: it parses and checks the packet, then
sends the reply prepared before it arrived if one fits (:class:`Replies`), or else computes it
now and sends that.  Bookkeeping runs after the send.  A packet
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
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Protocol, Self

from rtctl.drivers.link import LogThrottle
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
from rtctl.drivers.rsi_watch import ReplyWatch
from rtctl.errors import ProtocolError, RobotLinkError

log = logging.getLogger(__name__)


class Replies(Protocol):
    """What answers the robot's packets (the runtime's ReplyPreparer, rtctl/runtime/prepared.py)."""

    def take(self, ipoc: int, delay: int | None, t_rx_ns: int) -> bytes | None:
        """The reply prepared for the packet with this IPOC and Delay, if one was and still fits
        it.  The rest of the packet is read after the reply is sent, and given to ``committed``."""
        ...

    def committed(self, pkt: RobotPacket, t_rx_ns: int) -> None:
        """The reply from ``take`` was sent: the packet's bookkeeping."""
        ...

    def compute(self, pkt: RobotPacket, t_rx_ns: int) -> tuple[float, ...]:
        """The packet's reply values, computed on its arrival (nothing prepared fits it)."""
        ...

    def hold(self) -> tuple[float, ...]:
        """The reply values that keep the robot still (a malformed packet's, a failed cycle's)."""
        ...

    def stop(self) -> bool:
        """Stop 1 in the reply: the path is done and RSI_MOVECORR() may return on the robot."""
        ...

    def held(self, pkt: RobotPacket, t_rx_ns: int, t_tx_ns: int) -> None:
        """The reply watch answered this packet "stay still" while the loop stalled: book it."""
        ...

    def after_reply(self) -> None:
        """The reply is out: deferred work (the estimator's updates, the next preparation)."""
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
    """``async with RsiLink(host, port, robot, replies, builder) as link:`` binds; leaving closes."""

    def __init__(
        self,
        host: str,
        port: int,
        robot_address: str,
        replies: Replies,
        builder: ReplyBuilder,
        max_datagram_bytes: int = 2048,
        on_reply: Callable[[int, int, int], None] | None = None,
        cycle_ms: int = 4,
        on_stall: Callable[[str], None] | None = None,
        watch: bool = True,
    ) -> None:
        self.host, self.port, self.robot_address = host, port, robot_address
        self.replies = replies
        self.builder = builder
        self.max_datagram_bytes = max_datagram_bytes
        self.on_reply = on_reply  # (ipoc, t_rx_ns, t_tx_ns), e.g. to stamp the recording
        self.counters = LinkCounters()
        self._transport: asyncio.DatagramTransport | None = None
        # A flood of bad packets must not turn into a flood of log lines in the cycle, nor one
        # kind hide another: at most one line a second per kind (its clock: tests inject one).
        self.throttle = LogThrottle(log)
        self.cycle_ms = cycle_ms
        # The reply path's liveness check (drivers/rsi_watch.py): on_stall hears of a stall once
        # the loop runs again.  watch=False only for tests that stall their own loop on purpose.
        self.on_stall, self._watched = on_stall, watch
        self.watch: ReplyWatch | None = None
        self.heartbeat_ns = 0  # when this loop last read a datagram (the watch's heartbeat)

    @property
    def healthy(self) -> bool:
        """Something answers the robot if this loop stops: the watch thread runs and can."""
        return self.watch is None or self.watch.healthy

    @property
    def bound_port(self) -> int:
        if self._transport is None:
            raise RobotLinkError("the RSI socket is not bound (use the link inside `async with`)")
        return int(self._transport.get_extra_info("sockname")[1])

    def _warn(self, msg: str, *args: object) -> None:
        self.throttle.warning(msg + " (counters: %s)", *args, self.counters)

    def _on_datagram(self, data: bytes, addr: tuple[str | object, ...], t_rx: int | None = None) -> None:
        if t_rx is None:
            t_rx = time.monotonic_ns()
        self.heartbeat_ns = t_rx
        watch = self.watch
        if watch is not None and watch.busy and self._superseded(watch, data, addr, t_rx):
            return
        c = self.counters
        if addr[0] != self.robot_address:
            c.foreign += 1
            self._warn("ignored datagram from %s (not the robot %s)", addr[0], self.robot_address)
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
        except Exception as exc:  # ProtocolError by contract; anything else is a parser bug, and
            # raising out of datagram_received would leave the robot's cycle unanswered.
            c.malformed += 1
            what = "" if isinstance(exc, ProtocolError) else f"parser bug, {type(exc).__name__}: "
            ipoc = extract_ipoc(data)
            if ipoc is None:
                c.no_ipoc += 1
                self._warn("RSI datagram without a readable IPOC not answered: %s%s", what, exc)
                return
            self._warn("malformed RSI packet answered with hold: %s%s", what, exc)
            self._send(self.builder.build(ipoc, self.replies.hold()), addr, ipoc, t_rx)
            return
        delay: int | None
        if head is not None:
            ipoc, delay = head[0], head[1]
        else:
            assert pkt is not None
            ipoc, delay = pkt.ipoc, pkt.delay
        replies = self.replies
        try:
            reply = replies.take(ipoc, delay, t_rx)
        except Exception:  # a bug there: the reply is computed now, as without preparation
            c.handler_errors += 1
            log.exception("prepared reply failed; computing this one on arrival")
            reply = None
        if reply is not None:
            self._sendto(reply, addr)
            t_tx = time.monotonic_ns()
            try:
                replies.committed(_whole(pkt, head), t_rx)
            except Exception:
                c.handler_errors += 1
                log.exception("bookkeeping after a prepared reply failed")
            self._sent(ipoc, t_rx, t_tx)
            return
        try:
            corr = replies.compute(_whole(pkt, head), t_rx)
        except Exception:  # a bug in the cycle must still leave the robot answered and still
            c.handler_errors += 1
            log.exception("control cycle failed; answering with hold")
            corr = replies.hold()
        self._send(self.builder.build(ipoc, corr, replies.stop()), addr, ipoc, t_rx)

    def _superseded(self, watch: ReplyWatch, data: bytes, addr: tuple[str | object, ...], t_rx: int) -> bool:
        """Book what the reply watch answered while the loop stalled, in IPOC order with this
        datagram; True if the watch answered a later cycle than this one, which then is done.

        The loop may have read this datagram just before it was held up, and the watch, finding
        the next ones waiting, answered them meanwhile: the robot has had the answer to a later
        cycle.  This one is answered "stay still" now (late, like the watch's first; a late reply
        the robot takes as a later cycle's moves nothing) and booked as the watch's are, before
        theirs, so the recording and the RSI session see the cycles in the robot's order.
        """
        answered = watch.take_answered()
        ipoc = extract_ipoc(data) if addr[0] == self.robot_address else None
        earlier = [a for a in answered if ipoc is None or a.ipoc <= ipoc]
        later = [a for a in answered if ipoc is not None and a.ipoc > ipoc]
        for a in earlier:
            self._booked(a.data, a.t_rx_ns, a.t_tx_ns)
        if ipoc is None or not later:
            return False
        self._sendto(self.builder.build(ipoc, self.replies.hold()), addr)
        self._booked(data, t_rx, time.monotonic_ns())
        for a in later:
            self._booked(a.data, a.t_rx_ns, a.t_tx_ns)
        return True

    def _booked(self, data: bytes, t_rx: int, t_tx: int) -> None:
        """A packet answered "stay still" by the reply watch (drivers/rsi_watch.py), or late by
        the loop once the watch had answered a later one, booked as if this loop had answered it
        in its cycle: counted, and recorded."""
        c = self.counters
        c.received += 1
        c.replied += 1
        try:
            head = fast_head(data)
            pkt = parse_full(data) if head is None else fast_packet(head)
        except ProtocolError:
            c.malformed += 1  # answered "stay still" as the link would have; nothing to book
            return
        try:
            self.replies.held(pkt, t_rx, t_tx)
        except Exception:
            c.handler_errors += 1
            log.exception("booking a packet the reply watch answered failed")

    def _send(self, reply: bytes, addr: tuple[str | object, ...], ipoc: int, t_rx: int) -> None:
        self._sendto(reply, addr)
        self._sent(ipoc, t_rx, time.monotonic_ns())

    def _sendto(self, reply: bytes, addr: tuple[str | object, ...]) -> None:
        if self._transport is not None:  # None once the link is closing: nothing to answer on
            self._transport.sendto(reply, addr)

    def _sent(self, ipoc: int, t_rx: int, t_tx: int) -> None:
        c = self.counters
        c.replied += 1
        c.last_reply_ns = t_tx - t_rx
        c.max_reply_ns = max(c.max_reply_ns, c.last_reply_ns)
        if self.on_reply is not None:
            self.on_reply(ipoc, t_rx, t_tx)
        self.replies.after_reply()  # deferred work, now that the robot has its answer

    async def __aenter__(self) -> Self:
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=(self.host, self.port)
            )
        except OSError as exc:
            raise RobotLinkError(f"cannot bind RSI socket {self.host}:{self.port}: {exc}") from exc
        self._transport = transport
        if self._watched:
            sock = transport.get_extra_info("socket")
            own = socket.fromfd(sock.fileno(), sock.family, sock.type)  # a duplicate, the watch's
            self.watch = ReplyWatch(
                own,
                self.robot_address,
                self.builder,
                self.replies.hold,
                lambda: self.heartbeat_ns,
                self.cycle_ms,
                self.on_stall,
                self._booked,
            )
            self.watch.start(loop)
        log.info("RSI listening on %s:%d for robot %s", self.host, self.bound_port, self.robot_address)
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self.watch is not None:
            self.watch.stop()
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
