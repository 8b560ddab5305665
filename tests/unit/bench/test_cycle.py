"""rtctl bench cycle: the echo floor answers with the right IPOC; the summary maths and table."""

from __future__ import annotations

import asyncio
import math
import socket
from typing import Any

import numpy as np
import pytest

from rtctl.bench.cycle import format_table, goal_verdict, latency_summary, new_alarms, p50_ratio
from rtctl.bench.echo import EchoProtocol, reply_for
from rtctl.drivers.rsi_protocol import CART
from rtctl.sim.krc4 import Krc4Config, Krc4Emulator, _parse_reply
from rtctl.sim.world import World


def robot_packet(ipoc: int) -> bytes:
    """The exact datagram the KRC4 emulator sends."""
    return Krc4Emulator(Krc4Config(), World())._packet(ipoc)


def test_reply_echoes_the_ipoc_in_a_sen_the_robot_accepts() -> None:
    reply = reply_for(robot_packet(1_000_004))
    assert reply is not None and reply.startswith(b'<Sen Type="ImFree">')
    assert _parse_reply(reply, "RKorr", CART) == (1_000_004, [0.0] * 6)


@pytest.mark.parametrize("bad", [b"<Rob></Rob>", b"<IPOC>12", b"<IPOC>x1</IPOC>", b""])
def test_datagram_without_a_valid_ipoc_gets_no_reply(bad: bytes) -> None:
    assert reply_for(bad) is None


async def test_echo_process_protocol_answers_over_udp() -> None:
    loop = asyncio.get_running_loop()
    transport, proto = await loop.create_datagram_endpoint(EchoProtocol, local_addr=("127.0.0.1", 0))
    port = transport.get_extra_info("sockname")[1]
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.setblocking(False)
    try:
        robot.bind(("127.0.0.1", 0))
        for ipoc in (4711, 4715):
            robot.sendto(robot_packet(ipoc), ("127.0.0.1", port))
            data = await asyncio.wait_for(loop.sock_recv(robot, 4096), 2.0)
            assert _parse_reply(data, "RKorr", CART) == (ipoc, [0.0] * 6)
        assert proto.answered == 2
    finally:
        robot.close()
        transport.close()


def test_latency_summary_matches_numpy_linear_percentiles() -> None:
    lat = [float(x) for x in range(1, 1001)]  # 1 … 1000 µs
    s = latency_summary(lat)
    # Linear interpolation between order statistics: p = 1 + (n − 1)·q.
    assert s["p50"] == pytest.approx(500.5)
    assert s["p99"] == pytest.approx(990.01)
    assert s["p99.9"] == pytest.approx(999.001)
    assert s["max"] == 1000.0 and s["n"] == 1000
    rng = np.random.default_rng(1)
    x = rng.exponential(200.0, 5000)
    assert latency_summary(list(x))["p99.9"] == pytest.approx(float(np.percentile(x, 99.9)))


def test_latency_summary_of_nothing_is_nan() -> None:
    s = latency_summary([])
    assert s["n"] == 0 and math.isnan(s["p50"]) and math.isnan(s["max"])


def _result(p50: float, p999: float, late: int) -> dict[str, Any]:
    return {
        "cycles": 15000,
        "late_replies": late,
        "latency_us": {"p50": p50, "p99": p999 / 2, "p99.9": p999, "max": 2 * p999, "n": 15000},
    }


def test_table_ratio_and_verdict() -> None:
    results = {"daemon": _result(300.0, 900.0, 0), "echo": _result(100.0, 400.0, 0)}
    assert p50_ratio(results) == pytest.approx(3.0)
    table = format_table(results)
    lines = table.splitlines()
    assert lines[0].split() == ["target", "cycles", "p50", "p99", "p99.9", "max", "late"]
    assert lines[2].split() == ["daemon", "15000", "300", "450", "900", "1800", "0"]
    assert "p50(daemon) / p50(echo) = 3.00" in table
    assert goal_verdict(results["daemon"]) == "meets"
    assert goal_verdict(_result(300.0, 900.0, 1)) == "misses"  # one late reply is a miss
    assert goal_verdict(_result(300.0, 1000.0, 0)) == "misses"  # p99.9 must be *below* 1 ms
    assert p50_ratio({"daemon": results["daemon"]}) is None


def test_new_alarms_from_the_daemons_sliding_window() -> None:
    a, b, c, d = ({"code": x, "message": x, "acked": False} for x in "abcd")
    assert new_alarms([a, b], [a, b, c]) == [c]
    assert new_alarms([a, b, c], [b, c, d]) == [d]  # the window slid by one
    assert new_alarms([a], [{**a, "acked": True}]) == []  # an ack is not a new alarm
    assert new_alarms([], [a, b]) == [a, b]


@pytest.mark.parametrize(("fifo", "awake"), [(True, "held"), (False, "free")])
def test_the_echo_floor_runs_under_the_daemons_scheduling(fifo: bool, awake: str, tmp_path: Any) -> None:
    # The echo is the floor the daemon is judged against: under --fifo it must run SCHED_FIFO at
    # the daemon's priority, or the daemon is compared with a handicapped floor (it once was).
    import argparse

    from rtctl.bench.cycle import FIFO_ROBOT, FIFO_SENSOR, echo_target, target_priority

    args = argparse.Namespace(fifo=fifo, loop="asyncio", cpu_awake=awake, cpus="shared")
    echo, cell = echo_target(tmp_path, 49999, args, 10.0)
    assert target_priority(args) == (FIFO_SENSOR if fifo else None)
    if fifo:
        assert echo.argv[:3] == ["chrt", "-f", str(FIFO_SENSOR)]
        assert cell.argv[:3] == ["chrt", "-f", str(FIFO_ROBOT)]
        assert echo.argv[-2:] == ["--cpu-wakeup-latency-us", "0"]  # as the daemon's default holds them
    else:
        assert "chrt" not in echo.argv and "chrt" not in cell.argv
        assert "--cpu-wakeup-latency-us" not in echo.argv


def test_split_cpus_put_the_target_alone_on_the_last_cpu_and_its_robot_on_the_others(tmp_path: Any) -> None:
    import argparse
    import os

    from rtctl.bench.cycle import FIFO_SENSOR, echo_target

    cpus = sorted(os.sched_getaffinity(0))
    args = argparse.Namespace(fifo=True, loop="asyncio", cpu_awake="held", cpus="split")
    if len(cpus) < 2:
        with pytest.raises(SystemExit, match="needs 2 CPUs or more"):
            echo_target(tmp_path, 49999, args, 10.0)
        return
    echo, cell = echo_target(tmp_path, 49999, args, 10.0)
    # chrt first, then taskset: the priority and the placement both reach the Python process.
    assert echo.argv[:6] == ["chrt", "-f", str(FIFO_SENSOR), "taskset", "-c", str(cpus[-1])]
    assert cell.argv[3:6] == ["taskset", "-c", ",".join(str(c) for c in cpus[:-1])]


async def test_the_echo_stamps_its_own_processing_and_the_bench_reads_the_window(tmp_path: Any) -> None:
    import json
    import time

    from rtctl.bench.cycle import echo_processing

    loop = asyncio.get_running_loop()
    transport, proto = await loop.create_datagram_endpoint(
        lambda: EchoProtocol(max_stamps=2), local_addr=("127.0.0.1", 0)
    )
    port = transport.get_extra_info("sockname")[1]
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.setblocking(False)
    t0 = time.monotonic_ns()
    try:
        robot.bind(("127.0.0.1", 0))
        for ipoc in (4711, 4715, 4719):
            robot.sendto(robot_packet(ipoc), ("127.0.0.1", port))
            await asyncio.wait_for(loop.sock_recv(robot, 4096), 2.0)
    finally:
        robot.close()
        transport.close()
    t1 = time.monotonic_ns()
    assert proto.answered == 3 and len(proto.stamps) == 2  # bounded
    assert all(t0 <= rx < tx <= t1 for rx, tx in proto.stamps)
    f = tmp_path / "stamps.json"
    f.write_text(json.dumps({"answered": 3, "stamps_ns": [*proto.stamps, [t1 + 10, t1 + 20]]}))
    summary = echo_processing(f, t0, t1 + 1)  # the stamp after the window is left out
    assert summary["n"] == 2
    assert summary["max"] == max(tx - rx for rx, tx in proto.stamps) / 1000.0
    with pytest.raises(RuntimeError, match="left no stamps"):
        echo_processing(tmp_path / "missing.json", t0, t1)
