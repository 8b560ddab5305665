"""The wire process: the RSI socket's hot half, in a process of its own.

The daemon's event loop does everything between packets: it feeds the tracker's 1 kHz samples
to the estimator, prepares the next reply, writes the recording, answers the operator.  A robot
packet that arrives while one of those runs waits for it, up to a millisecond or two.  The wire
process does nothing but wait for the robot: it blocks in ``recvfrom`` on the RSI socket (shared
with the daemon), checks the packet as the link would (the robot's address, the size, the fast
shape of rsi_protocol.fast_head), and if the daemon has put a prepared reply for exactly this
packet in the :class:`OfferSlot` (its IPOC, its Delay, not past its deadline), sends it at once.
Every datagram is then forwarded to the daemon over a ``SOCK_SEQPACKET`` pair, marked answered
or not, with its receive and send times.  The daemon does all the rest, as it did with the socket
in its own loop: the bookkeeping of an answered packet, and everything about one not answered
(fallbacks, "stay still" for a malformed one, the counters) (drivers/rsi.py).

The offer is a reply in shared memory and a token (an ``eventfd`` that counts 1 while an offer
is open).  Whoever reads the token owns the offer: the wire to send it, the daemon to withdraw it
(a command, an alarm: Controller._drop_prepared).  The kernel hands it to exactly one of them,
and neither ever waits for the other: not a lock the daemon holds, which a thread of the
daemon's holding its GIL could keep the wire waiting on for milliseconds.  When the wire won, its
packet's forward is on its way, and the daemon reads it before it goes on (RsiLink.withdraw).

``python -m rtctl.drivers.rsi_wire [--rehearse] UDP_FD FORWARD_FD SLOT_FD TOKEN_FD ROBOT_ADDRESS
MAX_BYTES`` runs it without real-time settings (the tests); the daemon starts it through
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

from rtctl.drivers.rsi_protocol import fast_head
from rtctl.errors import ProtocolError

SLOT_BYTES = 4096
_HEAD = struct.Struct("<Iqqqq")  # reply length, offer number, IPOC, Delay, deadline (ns)
_REPLY_AT = 64

# A forward: answered?, rehearsed?, offer number, rx and tx times (ns, CLOCK_MONOTONIC), datagrams
# the wire could not forward so far, the sender's port and the length of its address; then the
# address and the datagram.
_FORWARD = struct.Struct("<BBqqqIHB")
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

    def offer(self, seq: int, ipoc: int, delay: int, deadline_ns: int, reply: bytes) -> None:
        """The reply for the packet with this IPOC and Delay, if it comes by ``deadline_ns``."""
        if len(reply) > SLOT_BYTES - _REPLY_AT:
            raise ValueError(f"a reply of {len(reply)} bytes does not fit the offer slot")
        self._mem[_REPLY_AT : _REPLY_AT + len(reply)] = reply
        _HEAD.pack_into(self._mem, 0, len(reply), seq, ipoc, delay, deadline_ns)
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
        if not self.reclaim():
            return None  # no open offer (withdrawn, or not made yet)
        # Read again now that it is ours: what was read before the token may have been the
        # last offer's, or the next one's being written.
        if not self._fits(ipoc, delay, t_rx_ns):
            os.eventfd_write(self.token_fd, 1)  # not ours to send: back to the daemon
            return None
        n, seq = _HEAD.unpack_from(self._mem, 0)[:2]
        return seq, self._mem[_REPLY_AT : _REPLY_AT + n]

    def _fits(self, ipoc: int, delay: int, t_rx_ns: int) -> bool:
        _n, _seq, o_ipoc, o_delay, deadline = _HEAD.unpack_from(self._mem, 0)
        return ipoc == o_ipoc and delay == o_delay and t_rx_ns <= deadline


@dataclass(frozen=True, slots=True)
class Forward:
    """A datagram as the wire received it, and whether it answered it."""

    answered: bool
    rehearsed: bool  # the wire rehearsed the check for it (serve's ``rehearse``)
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
    rehearsed: bool = False,
) -> bytes:
    host, port = _host_port(addr)
    h = host.encode("ascii", "replace")[:255]
    return _FORWARD.pack(answered, rehearsed, seq, t_rx_ns, t_tx_ns, dropped, port, len(h)) + h + data


def unpack_forward(msg: bytes) -> Forward:
    answered, rehearsed, seq, t_rx, t_tx, dropped, port, n = _FORWARD.unpack_from(msg)
    at = _FORWARD.size
    addr = (msg[at : at + n].decode("ascii"), port)
    return Forward(bool(answered), bool(rehearsed), seq, t_rx, t_tx, dropped, addr, msg[at + n :])


def _rehearse(sample: bytes, slot: OfferSlot) -> None:
    """What the next packet runs before its send, on a packet the check accepted before: the
    check, and the read of the offer (not of its token)."""
    head = fast_head(sample)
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
) -> int:
    """Answer the robot's packets from the slot and forward every datagram, until the daemon
    closes its end of ``forward`` (or a signal ends the process).

    ``rehearse``: between packets, once the daemon's offer is there (its token readable), run the
    packet's check and the offer's read on a packet the robot sent before and throw the result
    away, so that the next packet finds that code and data in the CPU's caches.  Between packets
    the daemon's own work (and on a VM, other guests) evicts them, and the check of a packet from
    cold caches took 32-48 µs where it takes 8-12 µs warm (2026-12-22).  The wait for the offer
    is a ``poll`` on the socket and the token together, so a packet that comes first is read at
    once; the rehearsal never reads the token, so it never takes the offer.
    """
    udp.setblocking(True)  # the daemon only sends on it, each send MSG_DONTWAIT (drivers/rsi.py)
    buf = bytearray(RECV_BYTES)
    view = memoryview(buf)
    dropped = 0
    sample = b""  # the first datagram of the robot's the check accepted: what is rehearsed on
    poller = select.poll()
    poller.register(udp.fileno(), select.POLLIN)
    poller.register(slot.token_fd, select.POLLIN)
    udp_fd = udp.fileno()
    while True:
        rehearsed = False
        if rehearse and sample and all(fd != udp_fd for fd, _ in poller.poll()):
            _rehearse(sample, slot)  # the offer came before the packet: warm up for it
            rehearsed = True
        n, addr = udp.recvfrom_into(buf)
        t_rx = time.monotonic_ns()
        data = bytes(view[:n])
        answered, seq, t_tx = False, 0, 0
        if addr[0] == robot_address and n <= max_bytes:
            try:
                head = fast_head(data)
            except ProtocolError:
                head = None  # the daemon names what is wrong with it
            if head is not None and not sample:
                sample = data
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
        msg = pack_forward(answered, seq, t_rx, t_tx, dropped, addr, data, rehearsed)
        try:
            forward.send(msg, socket.MSG_DONTWAIT)
        except BlockingIOError:
            dropped += 1  # the daemon has not read for many cycles: it is stalled, not the wire
        except (BrokenPipeError, ConnectionResetError):
            return 0  # the daemon is gone


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    rehearse = bool(args) and args[0] == "--rehearse"
    args = args[1:] if rehearse else args
    if len(args) != 6:
        print(
            "usage: rsi_wire [--rehearse] UDP_FD FORWARD_FD SLOT_FD TOKEN_FD ROBOT_ADDRESS MAX_BYTES",
            file=sys.stderr,
        )
        return 2
    udp_fd, fwd_fd, slot_fd, token_fd = (int(a) for a in args[:4])
    # The daemon stops it with SIGTERM; and it must not outlive a daemon that died without.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    _exit_with_parent()
    udp = socket.socket(fileno=udp_fd)
    forward = socket.socket(fileno=fwd_fd)
    return serve(udp, forward, OfferSlot(slot_fd, token_fd), args[4], int(args[5]), rehearse)


def _exit_with_parent() -> None:
    import ctypes

    pr_set_pdeathsig = 1  # <sys/prctl.h>
    ctypes.CDLL(None).prctl(pr_set_pdeathsig, signal.SIGTERM)


if __name__ == "__main__":
    sys.exit(main())
