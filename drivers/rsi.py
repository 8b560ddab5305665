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

With ``wire_command`` the socket's hot half runs in a process of its own (drivers/rsi_wire.py):
it sends the prepared replies the moment their packet is checked, without waiting for this
process's event loop, and forwards every datagram here.  This side then does what it does with
the socket in its own loop, for every datagram the wire did not answer, and the bookkeeping for
those it did.  If the wire process goes, the link reads the socket itself again.
"""

from __future__ import annotations

import asyncio
import logging
import select
import socket
import subprocess
import time
from collections import deque
from collections.abc import Callable, Sequence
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
from rtctl.drivers.rsi_wire import RECV_BYTES, Forward, OfferSlot, unpack_forward
from rtctl.errors import ProtocolError, RobotLinkError

log = logging.getLogger(__name__)

CycleHandler = Callable[[RobotPacket, int], tuple[float, ...]]
SafeReply = Callable[[], tuple[float, ...]]
# How long the link waits for the forward of a packet the wire answered with an offer this side
# is withdrawing (RsiLink.withdraw): the wire sends it right after its reply, microseconds later.
WIRE_FORWARD_TIMEOUT_S = 0.05
WIRE_STOP_TIMEOUT_S = 1.0


class PreparedReplies(Protocol):
    """Replies made before their packet arrives (the runtime's rtctl/runtime/prepared.py)."""

    def take(self, ipoc: int, delay: int | None, t_rx_ns: int) -> bytes | None:
        """The reply for the packet with this IPOC and Delay, if one was prepared and still fits
        it.  The rest of the packet is read after the reply is sent, and given to ``committed``."""
        ...

    def committed(self, pkt: RobotPacket, t_rx_ns: int) -> None:
        """The reply from ``take`` was sent: the packet's bookkeeping."""
        ...

    def taken(self, seq: int, ipoc: int, t_rx_ns: int) -> None:
        """The wire process sent offer ``seq`` (RsiLink.offer) in answer to the packet with this
        IPOC; ``committed`` follows, as after ``take``."""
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
        wire_command: Sequence[str] | None = None,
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
        # The wire process (drivers/rsi_wire.py): the command that starts it, without its fds.
        self.wire_command = wire_command
        self.wire_state = "off"  # "off": this loop reads the socket; "process"; "lost": read here again
        self.wire_dropped = 0  # datagrams the wire could not forward (this side not reading)
        self.wire_warmed = 0  # datagrams the wire warmed up for (drivers/rsi_wire.py, _Warmup)
        self.on_wire_lost: Callable[[str], None] | None = None  # e.g. to raise an alarm
        self._sock: socket.socket | None = None  # the socket, when the wire shares it
        self._wire: subprocess.Popen[bytes] | None = None
        self._forwards: socket.socket | None = None
        self._slot: OfferSlot | None = None
        self._backlog: deque[Forward] = deque()  # read while waiting for one answer (withdraw)

    @property
    def bound_port(self) -> int:
        if self._sock is not None:
            return int(self._sock.getsockname()[1])
        assert self._transport is not None
        return int(self._transport.get_extra_info("sockname")[1])

    def _warn(self, kind: str, msg: str, *args: object) -> None:
        # Rate-limited per kind, at most one line a second each: a flood of bad packets must not
        # turn into a flood of log lines in the cycle, nor one kind hide another.
        now = self.log_clock()
        if now - self._last_log_s.get(kind, -1e9) > 1.0:
            self._last_log_s[kind] = now
            log.warning(msg + " (counters: %s)", *args, self.counters)

    def _on_datagram(self, data: bytes, addr: tuple[str | object, ...], t_rx: int | None = None) -> None:
        if t_rx is None:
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
                self._sendto(reply, addr)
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
        self._sendto(reply, addr)
        self._sent(ipoc, t_rx, time.monotonic_ns())

    def _sendto(self, reply: bytes, addr: tuple[str | object, ...]) -> None:
        if self._sock is None:
            assert self._transport is not None
            self._transport.sendto(reply, addr)
            return
        try:  # never blocking: the wire keeps the shared socket blocking for its recvfrom
            self._sock.sendto(reply, socket.MSG_DONTWAIT, addr)
        except OSError as exc:
            log.warning("RSI socket error: %s", exc)

    def _sent(self, ipoc: int, t_rx: int, t_tx: int) -> None:
        c = self.counters
        c.replied += 1
        c.last_reply_ns = t_tx - t_rx
        c.max_reply_ns = max(c.max_reply_ns, c.last_reply_ns)
        if self.on_reply is not None:
            self.on_reply(ipoc, t_rx, t_tx)
        if self.after_reply is not None:
            self.after_reply()  # deferred work (estimator updates), now that the robot has its answer

    # ----- the wire process (drivers/rsi_wire.py) -----

    def offer(self, seq: int, ipoc: int, delay: int, deadline_ns: int, reply: bytes, due_ns: int = 0) -> bool:
        """Hand a prepared reply to the wire, for the packet with this IPOC and Delay arriving by
        ``deadline_ns`` (expected at ``due_ns``); False when there is no wire to take it (then
        ``take`` is asked)."""
        if self.wire_state != "process":
            return False
        assert self._slot is not None
        self._slot.offer(seq, ipoc, delay, deadline_ns, reply, due_ns)
        return True

    def withdraw(self, seq: int) -> None:
        """Offer ``seq`` is not to be sent.  If the wire sent it already, the packet it answered
        is booked (``PreparedReplies.taken``, ``committed``) before this returns, so that whatever
        withdraws it (a command, an alarm) comes after that packet, as it did in time."""
        if self.wire_state != "process":
            return
        slot, forwards = self._slot, self._forwards
        assert slot is not None and forwards is not None
        if not slot.withdraw():
            return
        # The wire holds it: it sent it (the forward says so), or it gives it back (the packet it
        # had been read for did not fit it after all).
        for queued in self._backlog:
            if queued.answered and queued.seq == seq:
                self._backlog.remove(queued)
                self._dispatch(queued)
                return
        deadline = time.monotonic() + WIRE_FORWARD_TIMEOUT_S
        while (left := deadline - time.monotonic()) > 0:
            if slot.reclaim():
                break  # given back: withdrawn
            if forwards.fileno() not in select.select([forwards.fileno(), slot.token_fd], [], [], left)[0]:
                continue
            try:
                f = self._read_forward()
            except BlockingIOError:
                continue
            if f is None:
                return  # the wire is gone (_wire_lost has said so)
            if f.answered and f.seq == seq:
                self._dispatch(f)
                break
            self._backlog.append(f)  # earlier datagrams: in order, once this one is booked
        else:
            self._wire_lost(
                f"it took offer {seq} but neither forwarded its packet nor gave it back within "
                f"{WIRE_FORWARD_TIMEOUT_S} s"
            )
        if self._backlog:
            asyncio.get_running_loop().call_soon(self._on_forwards)

    def _read_forward(self) -> Forward | None:
        assert self._forwards is not None
        try:
            msg = self._forwards.recv(RECV_BYTES + 512)
        except BlockingIOError:
            raise
        except OSError as exc:
            self._wire_lost(f"its socket failed: {exc}")
            return None
        if not msg:
            code = self._wire.poll() if self._wire is not None else None
            self._wire_lost(f"it closed its end (exit code {code})")
            return None
        return unpack_forward(msg)

    def _on_forwards(self) -> None:
        """The forward socket is readable (the event loop's reader), or the backlog has some."""
        while True:
            if self._backlog:
                f: Forward | None = self._backlog.popleft()
            elif self.wire_state != "process":
                return
            else:
                try:
                    f = self._read_forward()
                except BlockingIOError:
                    return
                if f is None:
                    continue  # lost: what is in the backlog still gets its turn
            assert f is not None
            self._dispatch(f)

    def _dispatch(self, f: Forward) -> None:
        self.wire_dropped = max(self.wire_dropped, f.dropped)
        self.wire_warmed += f.warmed
        if not f.answered:
            self._on_datagram(f.data, f.addr, f.t_rx_ns)
            return
        c = self.counters
        c.received += 1
        head = fast_head(f.data)  # the wire's own check accepted it: it cannot fail here
        assert head is not None
        prep = self.prepared
        try:
            assert prep is not None, "the wire sent an offer with no preparer to book it"
            prep.taken(f.seq, head[0], f.t_rx_ns)
            prep.committed(fast_packet(head), f.t_rx_ns)
        except Exception:
            c.handler_errors += 1
            log.exception("bookkeeping after a reply the wire sent failed")
        self._sent(head[0], f.t_rx_ns, f.t_tx_ns)

    def _wire_lost(self, why: str) -> None:
        if self.wire_state != "process":
            return
        self.wire_state = "lost"
        msg = f"RSI wire process lost: {why}; the daemon answers the robot itself from now on"
        log.error(msg)
        loop = asyncio.get_running_loop()
        assert self._forwards is not None and self._sock is not None
        loop.remove_reader(self._forwards)
        self._sock.setblocking(False)
        loop.add_reader(self._sock, self._on_readable)
        self._stop_wire(kill=True)  # at once: the robot's packets are this loop's to answer now
        if self.on_wire_lost is not None:
            self.on_wire_lost(msg)

    def _on_readable(self) -> None:
        """The socket is this loop's again (the wire is lost): read what is there."""
        assert self._sock is not None
        while True:
            try:
                data, addr = self._sock.recvfrom(RECV_BYTES)
            except BlockingIOError:
                return
            except OSError as exc:
                log.warning("RSI socket error: %s", exc)
                return
            self._on_datagram(data, addr)

    def _start_wire(self, command: Sequence[str]) -> None:
        assert self._sock is not None
        self._slot = OfferSlot.create()
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        fds = (self._sock.fileno(), theirs.fileno(), self._slot.fd, self._slot.token_fd)
        argv = [*command, *(str(fd) for fd in fds), self.robot_address, str(self.max_datagram_bytes)]
        try:
            self._wire = subprocess.Popen(argv, pass_fds=fds, stdin=subprocess.DEVNULL)
        except OSError as exc:
            ours.close()
            raise RobotLinkError(f"cannot start the RSI wire process {argv[0]}: {exc}") from exc
        finally:
            theirs.close()
        ours.setblocking(False)
        self._forwards = ours
        asyncio.get_running_loop().add_reader(ours, self._on_forwards)
        self.wire_state = "process"
        log.info("RSI wire process %d answers the prepared replies", self._wire.pid)

    def _stop_wire(self, kill: bool = False) -> None:
        w, self._wire = self._wire, None
        if w is not None and w.poll() is None:
            if kill:
                w.kill()
            else:
                w.terminate()
            try:
                w.wait(WIRE_STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                w.kill()
                w.wait()
        if self._forwards is not None:
            self._forwards.close()
            self._forwards = None

    async def __aenter__(self) -> Self:
        loop = asyncio.get_running_loop()
        if self.wire_command is not None:
            self._sock = self._bind()
            try:
                self._start_wire(self.wire_command)
            except BaseException:
                self._sock.close()
                self._sock = None
                raise
        else:
            try:
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: _Protocol(self), local_addr=(self.host, self.port)
                )
            except OSError as exc:
                raise RobotLinkError(f"cannot bind RSI socket {self.host}:{self.port}: {exc}") from exc
            self._transport = transport
        log.info("RSI listening on %s:%d for robot %s", self.host, self.bound_port, self.robot_address)
        return self

    def _bind(self) -> socket.socket:
        try:
            family, kind, proto, _, where = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)[
                0
            ]
            sock = socket.socket(family, kind, proto)
        except OSError as exc:
            raise RobotLinkError(f"cannot bind RSI socket {self.host}:{self.port}: {exc}") from exc
        try:
            sock.bind(where)
        except OSError as exc:
            sock.close()
            raise RobotLinkError(f"cannot bind RSI socket {self.host}:{self.port}: {exc}") from exc
        return sock

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._sock is not None:
            loop = asyncio.get_running_loop()
            if self._forwards is not None:
                loop.remove_reader(self._forwards)
            if self.wire_state == "lost":
                loop.remove_reader(self._sock)
            self.wire_state = "off"
            self._stop_wire()
            self._sock.close()
            self._sock = None
        if self._slot is not None:
            self._slot.close()
            self._slot = None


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
