"""The KRC4 emulator's own stalls are not counted against the daemon (a real KRC4 never stalls)."""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable

import pytest

from rtctl.bench.echo import reply_for
from rtctl.sim.krc4 import OWN_LATENESS_S, Krc4Config, Krc4Emulator, Krc4Stats, schedule_after_send
from rtctl.sim.world import World
from rtctl.testing.sched import fifo, in_child


def run_against_sensor(
    on_cycle: Callable[[int], None], until_cycles: int, on_packet: Callable[[int], None] | None = None
) -> tuple[Krc4Stats, int]:
    """The emulator against a sensor thread that answers every packet at once; ``on_cycle(k)``
    is the emulator's own work each cycle, ``on_packet(k)`` its own while it builds the packet.
    Its stats and the cycles it ran."""
    sensor = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sensor.bind(("127.0.0.1", 0))
    sensor.settimeout(0.05)
    done = threading.Event()

    def answer() -> None:
        while not done.is_set():
            try:
                data, addr = sensor.recvfrom(4096)
            except TimeoutError:
                continue
            reply = reply_for(data)
            if reply is not None:
                sensor.sendto(reply, addr)

    cfg = Krc4Config(daemon_port=sensor.getsockname()[1], max_seconds=10.0, rsi_retry_s=-1.0)
    robot = Krc4Emulator(cfg, World())
    cycles = 0

    def count(dt_s: float) -> None:
        nonlocal cycles
        cycles += 1
        on_cycle(cycles)

    robot.on_cycle = count
    if on_packet is not None:
        build = robot._packet

        def built(ipoc: int) -> bytes:
            on_packet(cycles)
            return build(ipoc)

        robot._packet = built  # type: ignore[method-assign]
    peer = threading.Thread(target=answer, daemon=True)
    peer.start()
    robot.start()
    try:
        deadline = time.monotonic() + 8.0
        while cycles < until_cycles and not robot.stats.rsi_stopped and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        robot.stop()
        done.set()
        peer.join(2.0)
        sensor.close()
    return robot.stats, cycles


def test_a_stall_of_the_emulator_is_not_a_daemon_miss_and_stops_no_robot() -> None:
    def stall_once(k: int) -> None:
        if k == 100:
            time.sleep(0.6)  # the emulator's process stalls longer than the robot's Timeout

    st, cycles = run_against_sensor(stall_once, 300)
    assert cycles >= 300, "the robot stopped cycling"
    assert st.rsi_timeouts == 0 and not st.rsi_stopped
    assert st.own_overruns >= 1 and st.max_own_lateness_ms > 500.0
    # The stall is ours: counted as the daemon's, its 600 ms would be ~150 misses (and an RSI stop
    # at 100).  What the echo peer thread itself misses on a loaded machine is not the point, so
    # the bound is far below the stall and far above a busy scheduler's few.
    assert st.misses < 50, st.summary()


def test_a_stall_while_the_emulator_builds_its_packet_is_not_a_daemon_miss() -> None:
    """Its lateness is judged when it sends: a stall while it formats the packet (another thread
    of the cell holding the GIL, a garbage collection) moves its schedule on like any other.
    Judged before the packet was built, each of these 6 ms stalls took the sensor's whole cycle
    and was counted as a miss."""
    stalled = set(range(50, 250, 8))  # 25 packets

    def stall(k: int) -> None:
        if k in stalled:
            stalled.discard(k)
            time.sleep(0.006)

    st, cycles = run_against_sensor(lambda _k: None, 300, on_packet=stall)
    assert cycles >= 300 and not stalled, "the robot stopped cycling"
    assert st.own_late_sends >= 25 and st.max_own_lateness_ms > 1.5  # 6 ms less the cycle's rest
    # 25 misses if the stalls were the sensor's; a few of the peer thread's own at most.
    assert st.misses < 10, st.summary()


@pytest.mark.parametrize("late_ms", [0.5, 1.9, 2.5])
def test_a_packet_sent_late_still_gives_the_sensor_a_whole_cycle(late_ms: float) -> None:
    """However late the emulator sends (its own work ran over, or its process stalled), the reply
    is due a whole cycle after the packet, as from a real KRC4 that sends on its tick.  Judged by
    the old schedule a send 1.9 ms late left 2.1 ms, and a sensor answering in 2.2 ms missed cycle
    after cycle (85 of 409 in a threaded run here, against 14 with the schedule moved on)."""
    dt_s, t0_s, k = 0.004, 100.0, 7
    sent_s = t0_s + k * dt_s + late_ms / 1000.0
    t0_after = schedule_after_send(t0_s, sent_s - (t0_s + k * dt_s))
    reply_due_s = t0_after + (k + 1) * dt_s  # the next tick: the reply's deadline
    assert reply_due_s - sent_s == pytest.approx(dt_s, abs=1e-9)


def test_a_packet_sent_on_its_tick_keeps_the_robots_phase() -> None:
    # Within the sleep's own tolerance a send is on time: the robot's phase does not creep.
    assert schedule_after_send(100.0, 0.5 * OWN_LATENESS_S) == 100.0


_PRIORITY_CHILD = """
import json, sys, threading
from rtctl.sim.krc4 import _above_the_process
if sys.argv[1] == "fifo":
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))  # the process, as _realtime does
seen = {}
def ipo():
    _above_the_process()
    seen["ipo"] = now()
t = threading.Thread(target=ipo)
t.start(); t.join()
seen["rest"] = now()
print(json.dumps(seen))
"""


@pytest.mark.parametrize("policy", ["fifo", "other"])
def test_the_ipo_thread_runs_one_step_above_the_rest_of_a_real_time_emulator(policy: str) -> None:
    """At equal SCHED_FIFO priority on one CPU the robot's clock would wait for the tracker
    stream's loop to block."""
    if policy == "fifo" and os.geteuid() != 0:
        pytest.skip("needs root to run the child SCHED_FIFO")
    seen = in_child(_PRIORITY_CHILD, policy)
    if policy == "fifo":
        assert seen == {"ipo": fifo("11"), "rest": fifo("10")}
    else:  # not real time: nothing to be above, and nothing is changed
        assert seen == {"ipo": fifo("other"), "rest": fifo("other")}
