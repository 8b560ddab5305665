"""The wire process: the RSI socket's hot half, in a process of its own.

The daemon's event loop does everything between packets: it feeds the tracker's 1 kHz samples
to the estimator, prepares the next reply, writes the recording, answers the operator.  A robot
packet that arrives while one of those runs waits for it, up to a millisecond or two.  The wire
process does nothing but wait for the robot: it blocks in ``recvfrom`` on the RSI socket (shared
with the daemon), checks the packet as the link would (the robot's address, the size, the fast
shape of rsi_protocol.fast_head, by fast_check), and if the daemon has put a prepared reply for
exactly this packet in the :class:`OfferSlot` (its IPOC, its Delay, not past its deadline),
sends it at once.  Every datagram is then forwarded to the daemon over a ``SOCK_SEQPACKET``
pair, marked answered or not, with its receive and send times.  The daemon does all the rest,
as it did with the socket in its own loop: the bookkeeping of an answered packet, and
everything about one not answered (fallbacks, "stay still" for a malformed one, the counters)
(drivers/rsi.py).

The offer is a reply in shared memory and a token (an ``eventfd`` that counts 1 while an offer
is open).  Whoever reads the token owns the offer: the wire to send it, the daemon to withdraw it
(a command, an alarm: Controller._drop_prepared).  The kernel hands it to exactly one of them,
and neither ever waits for the other: not a lock the daemon holds, which a thread of the
daemon's holding its GIL could keep the wire waiting on for milliseconds.  When the wire won, its
packet's forward is on its way, and the daemon reads it before it goes on (RsiLink.withdraw).

``python -m rtctl.drivers.rsi_wire [--rehearse] [--spin-us N] UDP_FD FORWARD_FD SLOT_FD TOKEN_FD
ROBOT_ADDRESS MAX_BYTES`` runs it without real-time settings (the tests); the daemon starts it through
rtctl.runtime.wire.
"""

from __future__ import annotations

import mmap
import os
import select
import signal
import socket
import struct
import sys
import time
from dataclasses import dataclass

from rtctl.drivers.rsi_protocol import fast_check
from rtctl.errors import ProtocolError

SLOT_BYTES = 4096
_HEAD = struct.Struct("<Iqqqqq")  # reply length, offer number, IPOC, Delay, deadline, due (ns)
_FIT_AT, _FIT = 12, struct.Struct("<qqq")  # in _HEAD: IPOC, Delay, deadline (what take compares)
_REPLY = struct.Struct("<Iq")  # in _HEAD, first: reply length, offer number (what take sends)
_REPLY_AT = 64

# A forward: answered?, warmed up for?, offer number, rx and tx times (ns, CLOCK_MONOTONIC), datagrams
# the wire could not forward so far, the sender's port and the length of its address; then the
# address and the datagram.
_FORWARD = struct.Struct("<BBqqqIHB")
# While it spins, the wire rehearses this often.  Rehearsed only once before the spin, the check
# took 16-20 µs in the wire (p50, scratch stamps, 2026-12-22); rehearsed again and again, 13-15.
# A packet that comes during a rehearsal waits for it (5-15 µs) in the socket: back to back, the
# reply's p50 was 1-7 µs later than with one every 25 µs, for the same check (BENCHMARKS.md).
REHEARSE_EVERY_NS = 25_000
RECV_BYTES = 65536  # a whole UDP datagram: the daemon judges an oversized one, not the wire


class OfferSlot:
    """One prepared reply, shared between the daemon (``offer``, ``withdraw``, ``reclaim``) and
    the wire (``take``).  ``create()`` makes it; the wire opens it from the fds it inherits.

    The daemon writes an offer only while none is open (the last one booked or withdrawn), and
    the wire reads one only once it holds the token, so neither reads what the other is writing;
    the token's system calls order the memory between the two processes.
    """

    def __init__(self, fd: int, token_fd: int) -> None:
        self.fd, self.token_fd = fd, token_fd
        self._mem = mmap.mmap(fd, SLOT_BYTES)

    @classmethod
    def create(cls) -> OfferSlot:
        fd = os.memfd_create("rtctl-rsi-offer", 0)
        os.ftruncate(fd, SLOT_BYTES)
        return cls(fd, os.eventfd(0, os.EFD_NONBLOCK))

    def close(self) -> None:
        self._mem.close()
        os.close(self.fd)
        os.close(self.token_fd)

    def offer(self, seq: int, ipoc: int, delay: int, deadline_ns: int, reply: bytes, due_ns: int = 0) -> None:
        """The reply for the packet with this IPOC and Delay, if it comes by ``deadline_ns``;
        ``due_ns``: when the packet is expected (0: not known), for the wire's spin (``serve``)."""
        if len(reply) > SLOT_BYTES - _REPLY_AT:
            raise ValueError(f"a reply of {len(reply)} bytes does not fit the offer slot")
        self._mem[_REPLY_AT : _REPLY_AT + len(reply)] = reply
        _HEAD.pack_into(self._mem, 0, len(reply), seq, ipoc, delay, deadline_ns, due_ns)
        os.eventfd_write(self.token_fd, 1)  # open: from now on the wire may take it

    def withdraw(self) -> bool:
        """The open offer is not to be sent.  False: it will not be; True: the wire holds it, and
        either sent it (its packet's forward follows) or gives it back (``reclaim``)."""
        return not self.reclaim()

    def reclaim(self) -> bool:
        """Take the token back if it is there (withdrawn: the wire will not send the offer)."""
        try:
            os.eventfd_read(self.token_fd)
        except BlockingIOError:
            return False
        return True

    def take(self, ipoc: int, delay: int, t_rx_ns: int) -> tuple[int, bytes] | None:
        """The wire's side: (offer number, reply) if the open offer fits this packet; it is then
        the wire's to send, and no one else's."""
        if not self._fits(ipoc, delay, t_rx_ns):
            return None  # not for this packet: the token stays where it is
        try:
            os.eventfd_read(self.token_fd)
        except BlockingIOError:
            return None  # no open offer (withdrawn, or not made yet)
        # Read again now that it is ours: what was read before the token may have been the
        # last offer's, or the next one's being written.
        if not self._fits(ipoc, delay, t_rx_ns):
            os.eventfd_write(self.token_fd, 1)  # not ours to send: back to the daemon
            return None
        n, seq = _REPLY.unpack_from(self._mem, 0)
        return seq, self._mem[_REPLY_AT : _REPLY_AT + n]

    def due_hint(self) -> int:
        """When the open offer's packet is expected (0: not known).  Read without the token: a
        hint for when to wake, never a reason to send."""
        return int(_HEAD.unpack_from(self._mem, 0)[5])

    def _fits(self, ipoc: int, delay: int, t_rx_ns: int) -> bool:
        o_ipoc, o_delay, deadline = _FIT.unpack_from(self._mem, _FIT_AT)
        return ipoc == o_ipoc and delay == o_delay and t_rx_ns <= deadline


@dataclass(frozen=True, slots=True)
class Forward:
    """A datagram as the wire received it, and whether it answered it."""

    answered: bool
    warmed: bool  # the wire warmed up for it (serve's ``rehearse``, ``spin_ns``)
    seq: int  # the offer it answered with (answered only)
    t_rx_ns: int
    t_tx_ns: int  # after the wire's sendto (answered only)
    dropped: int  # forwards the wire could not hand over so far (the daemon not reading)
    addr: tuple[str, int]
    data: bytes


def pack_forward(
    answered: bool,
    seq: int,
    t_rx_ns: int,
    t_tx_ns: int,
    dropped: int,
    addr: object,
    data: bytes,
    warmed: bool = False,
) -> bytes:
    host, port = _host_port(addr)
    h = host.encode("ascii", "replace")[:255]
    return _FORWARD.pack(answered, warmed, seq, t_rx_ns, t_tx_ns, dropped, port, len(h)) + h + data


def unpack_forward(msg: bytes) -> Forward:
    answered, warmed, seq, t_rx, t_tx, dropped, port, n = _FORWARD.unpack_from(msg)
    at = _FORWARD.size
    addr = (msg[at : at + n].decode("ascii"), port)
    return Forward(bool(answered), bool(warmed), seq, t_rx, t_tx, dropped, addr, msg[at + n :])


def _rehearse(sample: bytes, slot: OfferSlot) -> None:
    """What the next packet runs before its send, on a packet the check accepted before: the
    check, and the read of the offer (not of its token)."""
    head = fast_check(sample)
    if head is not None:
        slot._fits(head[0], head[1], time.monotonic_ns())


def _host_port(addr: object) -> tuple[str, int]:
    if isinstance(addr, tuple) and len(addr) >= 2:
        return str(addr[0]), int(addr[1])
    return "", 0


def serve(
    udp: socket.socket,
    forward: socket.socket,
    slot: OfferSlot,
    robot_address: str,
    max_bytes: int,
    rehearse: bool = False,
    spin_ns: int = 0,
) -> int:
    """Answer the robot's packets from the slot and forward every datagram, until the daemon
    closes its end of ``forward`` (or a signal ends the process).

    Between packets the wire can warm up for the next one (:class:`_Warmup`): ``rehearse`` runs
    the check on an earlier packet once the offer is there, ``spin_ns`` keeps the CPU busy from
    that long before the packet is due until as long after it.
    """
    udp.setblocking(True)  # the daemon only sends on it, each send MSG_DONTWAIT (drivers/rsi.py)
    buf = bytearray(RECV_BYTES)
    view = memoryview(buf)
    dropped = 0
    warmup = _Warmup(udp, slot, rehearse, spin_ns) if rehearse or spin_ns > 0 else None
    while True:
        warmed = warmup is not None and warmup.until_packet()
        n, addr = udp.recvfrom_into(buf)
        t_rx = time.monotonic_ns()
        data = bytes(view[:n])
        answered, seq, t_tx = False, 0, 0
        if addr[0] == robot_address and n <= max_bytes:
            try:
                head = fast_check(data)
            except ProtocolError:
                head = None  # the daemon names what is wrong with it
            if head is not None and warmup is not None and not warmup.sample:
                warmup.sample = data  # the first the check accepted: what is rehearsed on
            # An offer is taken once: a repeated datagram finds it taken, and is the daemon's.
            offer = None if head is None else slot.take(head[0], head[1], t_rx)
            if offer is not None:
                seq, reply = offer
                try:
                    udp.sendto(reply, addr)
                except OSError as exc:  # taken all the same: the daemon books what it sent
                    print(f"rsi wire: sendto failed: {exc}", file=sys.stderr, flush=True)
                t_tx = time.monotonic_ns()
                answered = True
        msg = pack_forward(answered, seq, t_rx, t_tx, dropped, addr, data, warmed)
        try:
            forward.send(msg, socket.MSG_DONTWAIT)
        except BlockingIOError:
            dropped += 1  # the daemon has not read for many cycles: it is stalled, not the wire
        except (BrokenPipeError, ConnectionResetError):
            return 0  # the daemon is gone


class _Warmup:
    """What the wire does between packets, so that the next one finds the CPU warm.

    A CPU that slept between packets runs the packet's check 2-3 times slower than a warm one
    (32-48 µs against 8-15 µs in the wire on this project's VMs, 2026-12-22), and a rehearsal of
    the check a millisecond before the packet does not help: the sleep after it cools the CPU
    again.  What helps is not sleeping just before it.  So once the daemon's offer is there (its
    token readable; the offer names when its packet is due), the wire sleeps until ``spin_ns``
    before that, rehearses the check on an earlier packet of the robot's, and then polls the
    socket without sleeping until the packet comes, or until ``spin_ns`` after it was due (then
    it sleeps in ``recvfrom`` as before).  While it polls it rehearses again every
    ``REHEARSE_EVERY_NS``.  A packet that comes while it sleeps wakes it at once: every wait is a
    ``poll`` that includes the socket.  Nothing here reads the token, so nothing here can take
    the offer.
    """

    def __init__(self, udp: socket.socket, slot: OfferSlot, rehearse: bool, spin_ns: int) -> None:
        self.slot, self.rehearse, self.spin_ns = slot, rehearse, spin_ns
        self.sample = b""
        self._udp_fd = udp.fileno()
        self._offer = select.poll()  # the socket, or the offer's token
        self._offer.register(self._udp_fd, select.POLLIN)
        self._offer.register(slot.token_fd, select.POLLIN)
        self._packet = select.poll()  # the socket alone
        self._packet.register(self._udp_fd, select.POLLIN)
        self._alarm = _Alarm() if spin_ns > 0 else None
        if self._alarm is not None:
            self._until_alarm = select.poll()  # the socket, or the alarm
            self._until_alarm.register(self._udp_fd, select.POLLIN)
            self._until_alarm.register(self._alarm.fd, select.POLLIN)

    def until_packet(self) -> bool:
        """Wait for the next datagram, warming up for it if the offer comes first; True if it did."""
        if not self.sample or self._ready(self._offer.poll()):
            return False  # nothing to rehearse on yet, or the packet came before the offer
        due_ns = self.slot.due_hint()
        if self._alarm is not None and due_ns > 0:
            wake_ns = due_ns - self.spin_ns
            if wake_ns > time.monotonic_ns():
                self._alarm.at(wake_ns)
                if self._ready(self._until_alarm.poll()):
                    return False  # the packet came while the wire slept
        if self.rehearse:
            _rehearse(self.sample, self.slot)
        if self._alarm is not None and due_ns > 0:
            end_ns = due_ns + self.spin_ns
            rehearse_ns = time.monotonic_ns() + REHEARSE_EVERY_NS
            while not self._packet.poll(0) and (now_ns := time.monotonic_ns()) < end_ns:
                if self.rehearse and now_ns >= rehearse_ns:
                    _rehearse(self.sample, self.slot)  # the check's code and data kept hot
                    rehearse_ns = now_ns + REHEARSE_EVERY_NS
        return True

    def _ready(self, events: list[tuple[int, int]]) -> bool:
        return any(fd == self._udp_fd for fd, _ in events)


class _Alarm:
    """A ``timerfd`` that a ``poll`` waits on until an instant (CLOCK_MONOTONIC ns), at a
    precision ``poll``'s own millisecond timeout does not have (``os.timerfd_*`` only from
    Python 3.13)."""

    _TFD_TIMER_ABSTIME = 1

    def __init__(self) -> None:
        import ctypes

        self._libc = ctypes.CDLL(None, use_errno=True)
        self.fd = self._libc.timerfd_create(time.CLOCK_MONOTONIC, os.O_NONBLOCK | os.O_CLOEXEC)
        if self.fd < 0:
            raise OSError(ctypes.get_errno(), "timerfd_create failed")
        self._spec = (ctypes.c_long * 4)()  # struct itimerspec: interval (s, ns), value (s, ns)
        self._spec_ref = ctypes.byref(self._spec)

    def at(self, t_ns: int) -> None:
        """Readable from ``t_ns`` on (and no earlier expiry left over)."""
        try:
            os.read(self.fd, 8)
        except BlockingIOError:
            pass
        self._spec[2], self._spec[3] = divmod(t_ns, 1_000_000_000)
        if self._libc.timerfd_settime(self.fd, self._TFD_TIMER_ABSTIME, self._spec_ref, None) != 0:
            raise OSError("timerfd_settime failed")


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="rsi_wire")
    ap.add_argument("--rehearse", action="store_true", help="rehearse the check before each packet")
    ap.add_argument("--spin-us", type=float, default=0.0, help="stay awake this long around each packet")
    ap.add_argument("fds", nargs=4, type=int, metavar="FD", help="UDP_FD FORWARD_FD SLOT_FD TOKEN_FD")
    ap.add_argument("robot_address")
    ap.add_argument("max_bytes", type=int)
    args = ap.parse_args(sys.argv[1:] if argv is None else argv)
    udp_fd, fwd_fd, slot_fd, token_fd = args.fds
    # The daemon stops it with SIGTERM; and it must not outlive a daemon that died without.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    _exit_with_parent()
    udp = socket.socket(fileno=udp_fd)
    forward = socket.socket(fileno=fwd_fd)
    slot = OfferSlot(slot_fd, token_fd)
    spin_ns = round(args.spin_us * 1000)
    return serve(udp, forward, slot, args.robot_address, args.max_bytes, args.rehearse, spin_ns)


def _exit_with_parent() -> None:
    import ctypes

    pr_set_pdeathsig = 1  # <sys/prctl.h>
    ctypes.CDLL(None).prctl(pr_set_pdeathsig, signal.SIGTERM)


if __name__ == "__main__":
    sys.exit(main())
