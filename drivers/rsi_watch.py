"""The reply path's liveness check: a thread that answers the robot when the event loop does not.

The event loop answers every robot packet (drivers/rsi.py).  If it stops — a call that blocks, a
host stall that lets this thread run but not the loop, a bug that removes its reader — the robot
gets no reply, counts a late one every cycle and stops on its Timeout, and nothing on the loop
can say so.  This thread looks at the socket every half cycle, between the loop's replies
(:func:`next_look_ns`).  A datagram that has waited a
whole cycle while the loop read nothing is a stalled reply path: the thread logs an alarm, and
from then on reads the socket itself and answers each packet "stay still" (the link's hold
reply), until the loop runs again.  The loop, once back, takes the socket back
(a callback the thread queued on it runs) and raises the alarm where the operator sees
it (``on_stall``, for a stall of ALARM_STALL_MS or more; every stall is logged and counted).
The first stalled packet is answered late, the next on time: at most two packets go unanswered
in their cycle.

If the thread cannot answer (the socket fails), has died, or has not come round its loop for
STUCK_MS (alive but starved, or blocked in a call), :attr:`ReplyWatch.healthy` is false and the
daemon stops feeding the systemd watchdog: nothing guards the reply path any more.

The rule is :class:`StallRule`, a value over times, so it is tested with an injected clock.
"""

from __future__ import annotations

import asyncio
import logging
import os
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

from rtctl.drivers.rsi_protocol import ReplyBuilder, extract_ipoc

log = logging.getLogger(__name__)

RECV_BYTES = 65536  # a whole UDP datagram: a larger packet is the link's to refuse, not ours
# A stall this long is the operator's alarm (``on_stall``); a shorter one, which a loaded host
# makes now and then and which costs the robot a late reply at most, is logged and counted in
# the status's ``reply_watch``.  100 ms is 25 cycles: a quarter of the way to a typical RSI
# Timeout of 100 missed cycles.
ALARM_STALL_MS = 100.0
# The thread comes round its loop every half cycle; one that has not for this long could not have
# answered within a typical RSI Timeout (100 cycles of 4 ms) either.
STUCK_MS = 400.0


@dataclass(slots=True)
class StallRule:
    """When a datagram waiting in the socket means the loop has stopped reading it.

    >>> r = StallRule(cycle_ns=4_000_000)
    >>> r.stalled(0, waiting=True, heartbeat_ns=0)  # seen waiting: the loop may read it next
    False
    >>> r.stalled(2_000_000, waiting=True, heartbeat_ns=0)
    False
    >>> r.stalled(4_000_000, waiting=True, heartbeat_ns=0)  # a whole cycle, nothing read
    True
    >>> r.stalled(6_000_000, waiting=True, heartbeat_ns=5_000_000)  # the loop read one meanwhile
    False
    """

    cycle_ns: int
    _since_ns: int | None = None  # when a datagram was first seen waiting with no read since
    _heartbeat_ns: int = -1

    def stalled(self, now_ns: int, waiting: bool, heartbeat_ns: int) -> bool:
        """``waiting``: a datagram is in the socket now; ``heartbeat_ns``: when the loop last
        read one (the link's stamp).  True once a datagram has waited a cycle with no read."""
        if not waiting or heartbeat_ns != self._heartbeat_ns:
            self._heartbeat_ns = heartbeat_ns
            self._since_ns = now_ns if waiting else None
            return False
        if self._since_ns is None:
            self._since_ns = now_ns
        return now_ns - self._since_ns >= self.cycle_ns


class Answered(NamedTuple):
    """A packet the watch answered "stay still": for the loop to book."""

    ipoc: int
    data: bytes
    t_rx_ns: int
    t_tx_ns: int


@dataclass(slots=True)
class WatchCounters:
    stalls: int = 0  # times the thread took the socket over
    answered: int = 0  # packets it answered "stay still"
    longest_stall_ms: float = 0.0


class ReplyWatch:
    """``start()`` the thread once the socket is bound; ``stop()`` before it closes."""

    def __init__(
        self,
        sock: socket.socket,
        robot_address: str,
        builder: ReplyBuilder,
        hold: Callable[[], tuple[float, ...]],
        heartbeat_ns: Callable[[], int],
        cycle_ms: int,
        on_stall: Callable[[str], None] | None = None,
        book: Callable[[bytes, int, int], None] | None = None,
    ) -> None:
        self._sock = sock  # a duplicate of the link's socket: closing ours leaves the loop's
        self._robot = robot_address
        self._builder, self._hold, self._heartbeat = builder, hold, heartbeat_ns
        self._cycle_ns = cycle_ms * 1_000_000
        self._rule = StallRule(self._cycle_ns)
        self._on_stall = on_stall
        # The packets it answered (datagram, receive and send time, monotonic ns), for the loop
        # to book once it runs again: the recording holds every robot packet (``book``).
        self._book = book
        self._answered: deque[Answered] = deque(maxlen=100_000)
        # Held by the thread from reading a packet until it is in ``_answered``, and by the loop
        # to hand the socket back or take the answered ones: a packet the thread has read is
        # always booked before any later one the loop reads, so the recording stays in IPOC order.
        self._lock = threading.Lock()
        self.counters = WatchCounters()
        self.failed: str | None = None  # why the thread cannot answer the robot
        self._taken_since_ns: int | None = None  # the socket is ours since then
        self._loop: asyncio.AbstractEventLoop | None = None
        self._back = threading.Event()  # the loop ran again (loop_back)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rsi-watch", daemon=True)
        self.beat_ns = time.monotonic_ns()  # the thread's last round of its loop

    @property
    def healthy(self) -> bool:
        """The thread runs, comes round and can answer: the daemon feeds the systemd watchdog
        only then."""
        fresh = time.monotonic_ns() - self.beat_ns < STUCK_MS * 1e6
        return self.failed is None and self._thread.is_alive() and fresh

    def start(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop
        self._thread.start()

    def stop(self) -> None:
        """The thread ends within half a cycle (it closes its socket itself); this waits at most
        that long, on the loop."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(self._cycle_ns / 2e9)
        else:
            self._sock.close()

    def _returned(self, taken_ns: int) -> None:
        """On the loop, once it runs again: the socket is its own; the operator hears of it."""
        with self._lock:  # from here on the thread reads nothing more
            self._back.set()
        c = self.counters
        stalled_ms = (time.monotonic_ns() - taken_ns + self._cycle_ns) / 1e6  # it had waited a cycle
        c.longest_stall_ms = max(c.longest_stall_ms, stalled_ms)
        msg = (
            f"the event loop answering the robot stalled for {stalled_ms:.0f} ms; the reply watch "
            f"answered 'stay still' meanwhile ({c.answered} packets so far)"
        )
        log.warning("RSI reply path back: %s", msg)
        self.drain()
        if self._on_stall is not None and stalled_ms >= ALARM_STALL_MS:
            self._on_stall(msg)

    @property
    def busy(self) -> bool:
        """The thread holds the socket, or answered packets the loop has not booked yet: the
        loop takes them (:meth:`take_answered`) before it handles a datagram of its own."""
        return self._taken_since_ns is not None or bool(self._answered)

    def take_answered(self) -> list[Answered]:
        """On the loop: the packets the watch answered and nobody booked yet, oldest first (one
        it is answering right now included: this waits the few microseconds until it has sent
        the reply)."""
        with self._lock:
            answered = list(self._answered)
            self._answered.clear()
        return answered

    def drain(self) -> None:
        """On the loop: book the packets the watch answered, oldest first."""
        if self._book is not None:
            for a in self.take_answered():
                self._book(a.data, a.t_rx_ns, a.t_tx_ns)

    def _run(self) -> None:
        _one_step_up()
        half_s = self._cycle_ns / 2e9
        try:
            while not self._stop.is_set():
                self.beat_ns = time.monotonic_ns()
                if self._taken_since_ns is None:
                    self._watch()
                elif self._back.is_set():
                    self._rule = StallRule(self._cycle_ns)  # the loop gets a whole cycle from now
                    self._taken_since_ns = None  # and reads the socket again
                elif select.select([self._sock], [], [], half_s)[0]:
                    with self._lock:
                        if not self._back.is_set():  # the loop may have taken it back meanwhile
                            self._reply_waiting()
        except Exception as exc:  # OSError, ValueError (a closed socket), or a bug: either way
            # nothing would answer the robot if the loop stalled now
            self.failed = f"the reply watch cannot answer on the RSI socket: {exc!r}"
            log.error("%s; the systemd watchdog is no longer fed", self.failed)
        finally:
            self._sock.close()

    def _watch(self) -> None:
        now = time.monotonic_ns()
        time.sleep((next_look_ns(now, self._heartbeat(), self._cycle_ns) - now) / 1e9)
        waiting = bool(select.select([self._sock], [], [], 0)[0])
        now = time.monotonic_ns()
        if not self._rule.stalled(now, waiting, self._heartbeat()):
            return
        log.error(
            "RSI reply path stalled: a robot packet waited a cycle with the event loop reading "
            "nothing; the reply watch answers 'stay still' until the loop runs again"
        )
        self.counters.stalls += 1
        self._back.clear()
        self._taken_since_ns = now
        with self._lock:
            self._reply_waiting()  # the packet that waited first: late, but answered
        if self._loop is not None:
            try:  # runs once the loop is free again: that is what hands the socket back
                self._loop.call_soon_threadsafe(self._returned, now)
            except RuntimeError:  # the loop is closed: the daemon is going
                self._stop.set()

    def _reply_waiting(self) -> None:
        while True:
            try:
                data, addr = self._sock.recvfrom(RECV_BYTES, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return
            if addr[0] != self._robot:
                continue
            t_rx = time.monotonic_ns()
            ipoc = extract_ipoc(data)
            if ipoc is None:
                continue  # the link does not answer one either (drivers/rsi.py)
            self._sock.sendto(self._builder.build(ipoc, self._hold()), socket.MSG_DONTWAIT, addr)
            self._answered.append(Answered(ipoc, data, t_rx, time.monotonic_ns()))
            self.counters.answered += 1


def next_look_ns(now_ns: int, heartbeat_ns: int, cycle_ns: int) -> int:
    """When the watch next looks at the socket: every half cycle, a quarter cycle off the loop's
    last read (``heartbeat_ns``).

    Each look needs the GIL.  Taken while the loop answers a packet, it holds that reply up by the
    GIL's switch interval or more; a quarter cycle after a read is between the loop's reply and
    the next packet, due a whole cycle after the read.  If the loop stops reading, the looks go on
    every half cycle from its last read.

    >>> [next_look_ns(t, heartbeat_ns=10_000, cycle_ns=4_000) for t in (10_000, 11_000, 12_500, 20_000)]
    [11000, 13000, 13000, 21000]
    """
    first = heartbeat_ns + cycle_ns // 4
    if now_ns < first:
        return first
    half = cycle_ns // 2
    return first + ((now_ns - first) // half + 1) * half


def watch_priority(loop_priority: int) -> int:
    """The watch's SCHED_FIFO priority: one above the event loop's, below the kernel's threaded
    IRQs (50), which must still run before both (systemd/rtctl.service's LimitRTPRIO allows it)."""
    return min(loop_priority + 1, 49)


def _one_step_up() -> None:
    """Above the event loop's thread when the daemon runs SCHED_FIFO: on one CPU a loop that spins
    would otherwise never let this thread run (rtctl/runtime/rt.py sets the daemon's priority)."""
    try:
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            prio = watch_priority(os.sched_getparam(0).sched_priority)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except OSError as exc:
        log.warning("reply watch: stays at the daemon's priority (%s)", exc)
