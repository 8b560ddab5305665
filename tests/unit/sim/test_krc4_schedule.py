"""The KRC4 emulator's own stalls are not counted against the daemon (a real KRC4 never stalls)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

from rtctl.bench.echo import reply_for
from rtctl.sim.krc4 import Krc4Config, Krc4Emulator, Krc4Stats
from rtctl.sim.world import World


def run_against_sensor(
    answer_after_s: float, on_cycle: Callable[[int], None], until_cycles: int
) -> tuple[Krc4Stats, int]:
    """The emulator against a sensor thread that answers every packet ``answer_after_s`` after
    it came; ``on_cycle(k)`` is the emulator's own work each cycle.  Its stats and cycles run."""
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
                if answer_after_s > 0:
                    time.sleep(answer_after_s)
                sensor.sendto(reply, addr)

    cfg = Krc4Config(daemon_port=sensor.getsockname()[1], max_seconds=10.0, rsi_retry_s=-1.0)
    robot = Krc4Emulator(cfg, World())
    cycles = 0

    def count(dt_s: float) -> None:
        nonlocal cycles
        cycles += 1
        on_cycle(cycles)

    robot.on_cycle = count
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

    st, cycles = run_against_sensor(0.0, stall_once, 300)  # a sensor that answers at once
    assert cycles >= 300, "the robot stopped cycling"
    assert st.rsi_timeouts == 0 and not st.rsi_stopped
    assert st.own_overruns >= 1 and st.max_own_lateness_ms > 500.0
    # The stall is ours: counted as the daemon's, its 600 ms would be ~150 misses (and an RSI stop
    # at 100).  What the echo peer thread itself misses on a loaded machine is not the point, so
    # the bound is far below the stall and far above a busy scheduler's few.
    assert st.misses < 50, st.summary()


def test_a_sensor_answering_within_the_cycle_never_times_out_however_slow_the_emulators_own_cycle() -> None:
    """A sensor that answers each packet 2.2 ms after it came, with the emulator's own work per
    cycle taking 1.9 ms: together over 4 ms, so the emulator sends a little late every cycle.

    A real KRC4 sends on its tick whatever it has to do.  Judged by the old schedule, the late
    packet's reply had only what was left of the cycle, and once one missed, the wait for it ran
    to the deadline and the work came after it: 85 of 409 cycles missed here, against 14 with
    the schedule moved on (what is left is the answering thread's own scheduling)."""

    def busy(k: int) -> None:  # the emulator's own work (the twin's cut, say)
        t_end = time.perf_counter() + 0.0019
        while time.perf_counter() < t_end:
            pass

    st, cycles = run_against_sensor(0.0022, busy, 400)
    assert st.rsi_timeouts == 0 and not st.rsi_stopped, st.summary()
    assert cycles >= 400, "the robot stopped cycling"
    assert st.own_late_sends > 0  # the emulator did run late: the case this is about
    # A reply 2.2 ms after its packet has 1.8 ms to spare: what is missed is the answering thread's
    # own scheduling on a loaded machine, a few, never a run of them.
    assert st.max_consecutive_misses < 10, st.summary()
