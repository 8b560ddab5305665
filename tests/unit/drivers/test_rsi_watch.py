"""The reply path's liveness check: a stalled event loop is seen, said, and covered.

The rule is checked on an injected clock; the thread over loopback with a robot peer in this
process's own thread (the event loop is what is blocked, so the peer cannot live on it), counting
replies, not timing them.  tests/hil/test_reply_watch.py has the robot emulator's view.
"""

from __future__ import annotations

import asyncio
import socket
import sys
import threading
import time
from collections.abc import Iterator

import pytest

from rtctl.drivers.rsi import RsiLink, builder_for
from rtctl.drivers.rsi_watch import StallRule
from rtctl.runtime.daemon import GIL_SWITCH_S
from tests.unit.drivers.test_rsi_link import GOOD, OnArrival, sender

CYCLE_NS = 4_000_000


def test_a_datagram_waiting_a_whole_cycle_with_no_read_is_a_stall_and_a_read_ends_it() -> None:
    r = StallRule(CYCLE_NS)
    ms = 1_000_000
    # The loop reads every packet within microseconds: a tick may see one waiting, never twice.
    for k in range(100):
        hb = k * 4 * ms
        assert not r.stalled(hb + 1 * ms // 1000, waiting=(k % 7 == 0), heartbeat_ns=hb)
        assert not r.stalled(hb + 2 * ms, waiting=False, heartbeat_ns=hb + 1000)
    # The loop stops after its read at 400 ms: the next packet (404 ms) waits.
    hb = 400 * ms
    assert not r.stalled(402 * ms, waiting=False, heartbeat_ns=hb)
    assert not r.stalled(404 * ms + 10, waiting=True, heartbeat_ns=hb)  # seen waiting
    assert not r.stalled(406 * ms, waiting=True, heartbeat_ns=hb)  # half a cycle: not yet
    assert r.stalled(408 * ms + 10, waiting=True, heartbeat_ns=hb)  # a whole cycle: stalled
    # A loop slow by less than a cycle is no stall: it read one before the cycle was out.
    r2 = StallRule(CYCLE_NS)
    assert not r2.stalled(0, waiting=True, heartbeat_ns=0)
    assert not r2.stalled(3 * ms, waiting=True, heartbeat_ns=2 * ms)
    assert not r2.stalled(6 * ms, waiting=True, heartbeat_ns=2 * ms)  # waiting since 3 ms only
    assert r2.stalled(7 * ms, waiting=True, heartbeat_ns=2 * ms)


class Robot(threading.Thread):
    """Sends one packet every cycle for ``n`` cycles and keeps every reply it gets."""

    def __init__(self, port: int, n: int) -> None:
        super().__init__(daemon=True)
        self.port, self.n = port, n
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.001)
        self.replies: dict[int, bytes] = {}

    def run(self) -> None:
        t0 = time.monotonic()
        for k in range(self.n):
            ipoc = 1000 + 4 * k
            self.sock.sendto(GOOD.replace(b"{}", str(ipoc).encode()), ("127.0.0.1", self.port))
            while time.monotonic() < t0 + (k + 1) * 0.004:
                self._read()
        end = time.monotonic() + 1.0
        while len(self.replies) < self.n and time.monotonic() < end:
            self._read()

    def _read(self) -> None:
        try:
            data = self.sock.recv(4096)
        except TimeoutError:
            return
        ipoc = int(data.split(b"<IPOC>")[1].split(b"</IPOC>")[0])
        assert ipoc not in self.replies, f"IPOC {ipoc} answered twice"
        self.replies[ipoc] = data


@pytest.fixture
def daemon_switch_interval() -> Iterator[None]:
    """The daemon's GIL switch interval (rtctl/runtime/daemon.py): threads hand the GIL back in
    0.1 ms (GIL_SWITCH_S).  With Python's 5 ms a thread may keep the loop waiting a whole cycle."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(GIL_SWITCH_S)
    yield
    sys.setswitchinterval(before)


@pytest.mark.usefixtures("daemon_switch_interval")
async def test_a_blocked_event_loop_is_an_alarm_and_every_packet_still_gets_one_answer() -> None:
    stalls: list[str] = []
    link = RsiLink(
        "127.0.0.1",
        0,
        "127.0.0.1",
        OnArrival(),
        builder_for("ImFree", "cartesian", "RKorr", "AK", False, None),
        cycle_ms=4,
        on_stall=stalls.append,
    )
    async with link:
        robot = Robot(link.bound_port, n=150)  # 0.6 s
        robot.start()
        await asyncio.sleep(0.15)  # answered by the loop
        time.sleep(0.3)  # the loop blocks (a stuck call): about 75 packets come meanwhile
        await asyncio.sleep(0)  # the loop runs again: the watch's callback is queued
        for _ in range(400):
            if stalls:
                break
            await asyncio.sleep(0.005)
        await asyncio.to_thread(robot.join, 5.0)
        assert link.watch is not None and link.healthy  # it runs on, and could answer again
        counters = link.watch.counters
    # The block is said (a loaded host may add short stalls of its own: counted, not alarms).
    assert len(stalls) == 1 and "stalled for" in stalls[0]
    assert counters.stalls >= 1
    assert counters.longest_stall_ms >= 250.0  # the 300 ms block, seen within a cycle or two
    # Every packet had exactly one answer (Robot asserts no IPOC twice), none was lost.
    assert len(robot.replies) == 150
    held = sorted(i for i, r in robot.replies.items() if b'X="0.00000"' in r)
    moved = [i for i, r in robot.replies.items() if b'X="0.01000"' in r]
    assert len(held) == counters.answered and len(held) + len(moved) == 150
    # ... and every packet was booked on the loop: the watch's once the loop ran again, in order.
    replies = link.replies
    assert isinstance(replies, OnArrival)
    assert sorted(p.ipoc for p in replies.watched) == held == [p.ipoc for p in replies.watched]
    assert len(replies.packets) + len(replies.watched) == 150 == link.counters.received
    # The watch answered the stretch the loop was blocked: one run of consecutive IPOCs.
    runs = [k for k in range(1, len(held)) if held[k] != held[k - 1] + 4]
    longest = max(b - a for a, b in zip([0, *runs], [*runs, len(held)], strict=True))
    assert longest >= 60, held  # 75 packets in 0.3 s, less the one or two before the takeover


def idle_link() -> RsiLink:
    """A link on loopback with its watch, which no robot sends to."""
    builder = builder_for("ImFree", "cartesian", "RKorr", "AK", False, None)
    return RsiLink("127.0.0.1", 0, "127.0.0.1", OnArrival(), builder)


async def test_a_watch_that_cannot_answer_makes_the_link_unhealthy() -> None:
    link = idle_link()
    async with link:
        assert link.healthy
        assert link.watch is not None
        link.watch._sock.close()  # what a failing socket does to the thread: it cannot read
        for _ in range(200):
            if not link.healthy:
                break
            await asyncio.sleep(0.005)
        assert not link.healthy
        assert link.watch.failed is not None and "cannot answer" in link.watch.failed


async def test_a_watch_alive_but_stuck_makes_the_link_unhealthy_until_it_runs_again() -> None:
    link = idle_link()
    release = threading.Event()
    async with link:
        watch = link.watch
        assert watch is not None and link.healthy
        beat = watch._heartbeat
        # A call the thread makes every round blocks it, as a starved or wedged thread is: alive.
        watch._heartbeat = lambda: (release.wait(5.0), beat())[1]
        for _ in range(200):
            if not link.healthy:
                break
            await asyncio.sleep(0.005)
        assert not link.healthy and watch._thread.is_alive() and watch.failed is None
        release.set()
        for _ in range(200):
            if link.healthy:
                break
            await asyncio.sleep(0.005)
        assert link.healthy  # it came round again: the systemd watchdog is fed again


@pytest.mark.usefixtures("daemon_switch_interval")
async def test_a_packet_the_loop_read_before_it_stalled_is_booked_before_the_watchs_later_ones() -> None:
    """The loop reads IPOC 1004 and is held up before it handles it; the watch answers 1008 to
    1016 meanwhile.  The robot has had later answers: 1004 gets "stay still", and the bookings
    (the recording, the RSI session) stay in the robot's order."""
    link = idle_link()
    robot = sender("127.0.0.1")
    packet = lambda ipoc: GOOD.replace(b"{}", str(ipoc).encode())  # noqa: E731
    async with link:
        assert link.watch is not None
        to_link = ("127.0.0.1", link.bound_port)
        robot.sendto(packet(1000), to_link)
        for _ in range(200):
            await asyncio.sleep(0.002)
            if link.counters.replied:
                break
        # From here the loop is held up: 1004 is "read", and the next three wait in the socket.
        for ipoc in (1008, 1012, 1016):
            robot.sendto(packet(ipoc), to_link)
            time.sleep(0.004)
        end = time.monotonic() + 5.0
        while link.watch.counters.answered < 3 and time.monotonic() < end:
            time.sleep(0.002)
        assert link.watch.counters.answered == 3
        link._on_datagram(packet(1004), ("127.0.0.1", robot.getsockname()[1]))
        replies = link.replies
        assert isinstance(replies, OnArrival)
        assert replies.booked == [1000, 1004, 1008, 1012, 1016]
        assert [p.ipoc for p in replies.packets] == [1000]  # 1004 was not computed: it is too late
        assert link.counters.received == link.counters.replied == 5
    answers: dict[int, bytes] = {}
    while True:
        try:
            data = robot.recv(4096)
        except BlockingIOError:
            break
        answers[int(data.split(b"<IPOC>")[1].split(b"</IPOC>")[0])] = data
    robot.close()
    assert sorted(answers) == [1000, 1004, 1008, 1012, 1016]
    assert all(b'X="0.00000"' in answers[i] for i in (1004, 1008, 1012, 1016))  # "stay still"
