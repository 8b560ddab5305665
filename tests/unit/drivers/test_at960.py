"""AT960Tracker against hand-written protocol peers (docs/tracker-protocol.md) and the simulator."""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import AsyncIterator, Callable
from contextlib import AsyncExitStack, asynccontextmanager
from typing import Any

import pytest

from rtctl.configcheck import validated
from rtctl.drivers.at960 import AT960Config, AT960Tracker, parse_sample_line
from rtctl.drivers.tracker import TrackerStatus
from rtctl.errors import ConfigError, TrackerError
from rtctl.sim.at960 import AT960Server, AT960ServerConfig
from rtctl.sim.tracker_model import static_pose_source

GOOD = b"S 1 1000 2500.0123 -150.0041 812.3379 1.000000000 0.000000012 -0.000000087 0.000000044 0"


async def wait_for(pred: Callable[[], bool], timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        await asyncio.sleep(0.005)


def fast(port: int, **kw: Any) -> AT960Config:
    base: dict[str, Any] = dict(port=port, connect_timeout_s=1.0, reconnect_min_s=0.02, reconnect_max_s=0.1)
    base.update(kw)
    return AT960Config(**base)


@asynccontextmanager
async def line_peer(script: list[bytes], chunk: int | None = None) -> AsyncIterator[int]:
    """A TCP peer that sends ``script`` (raw bytes) to each client, optionally in small chunks."""

    async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        data = b"".join(script)
        step = chunk or max(1, len(data))
        for i in range(0, len(data), step):
            writer.write(data[i : i + step])
            await writer.drain()
        await reader.read()  # hold the connection until the client closes it
        writer.close()

    server = await asyncio.start_server(handle, "127.0.0.1", 0)
    try:
        yield server.sockets[0].getsockname()[1]
    finally:
        server.close()
        await server.wait_closed()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


# -- parsing --------------------------------------------------------------------------------------


def test_parse_sample_line_reads_every_field() -> None:
    s = parse_sample_line(GOOD, 42.0)
    assert not isinstance(s, str)
    assert (s.seq, s.t_tracker_s, s.t_rx_mono_s) == (1, 0.001, 42.0)
    assert s.position_mm == (2500.0123, -150.0041, 812.3379)
    assert s.quat_wxyz == (1.0, 0.000000012, -0.000000087, 0.000000044)
    assert s.status is TrackerStatus.OK


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (b"S 1 1000 nan 0 0 1 0 0 0 0", "non-finite"),
        (b"S 1 1000 0 0 0 1 0 inf 0 0", "non-finite"),
        (b"S 1 1000 0 0 -inf 1 0 0 0 0", "non-finite"),
        (b"S 1 1000 0 0 0 1 0 0", "fields"),
        (b"S 1 1000 0 0 0 1 0 0 0 0 7", "fields"),
        (b"X 1 1000 0 0 0 1 0 0 0 0", "fields"),
        (b"S 1 1000 0 zero 0 1 0 0 0 0", "non-numeric"),
        (b"S 1 1000 0 0 0 2 0 0 0 0", "unit length"),
        (b"S 1 1000 0 0 0 1 0 0 0 64", "reserved"),
        (b"S -1 1000 0 0 0 1 0 0 0 0", "seq"),
        (b"", "fields"),
    ],
)
def test_parse_sample_line_rejects_malformed(line: bytes, reason: str) -> None:
    result = parse_sample_line(line, 0.0)
    assert isinstance(result, str)
    assert reason in result


def test_status_bits_map_to_tracker_status() -> None:
    s = parse_sample_line(GOOD[:-1] + b"9", 0.0)
    assert not isinstance(s, str)
    assert s.status == TrackerStatus.BEAM_BROKEN | TrackerStatus.INVALID_6D
    assert not s.status.usable


def test_config_rejects_bad_values_naming_the_field() -> None:
    with pytest.raises(ConfigError, match=r"tracker\.at960\.port: must be in \[1, 65535\] \(got 70000\)"):
        validated(AT960Config(port=70000), prefix="tracker.at960")
    with pytest.raises(ConfigError, match=r"tracker\.at960\.connect_timeout_s: must be > 0 \(got 0\.0\)"):
        validated(AT960Config(connect_timeout_s=0.0), prefix="tracker.at960")


# -- stream handling against scripted peers -------------------------------------------------------


async def test_lines_split_across_reads_and_malformed_lines_are_counted_and_skipped() -> None:
    script = [
        b"H 1 1000 TEST\n",
        GOOD + b"\n",
        b"S 2 2000 nan 0 0 1 0 0 0 0\n",
        b"garbage\r\n",
        GOOD.replace(b"S 1 1000", b"S 3 3000") + b"\r\n",
        b"S 4 4000 0 0 0 3 0 0 0 0\n",
        GOOD.replace(b"S 1 1000", b"S 5 5000").replace(b"2500.0123", b"2600.5") + b"\n",
    ]
    async with line_peer(script, chunk=7) as port, AT960Tracker(fast(port)) as tracker:
        await wait_for(lambda: tracker.counters.samples + tracker.counters.malformed >= 6)
        assert tracker.counters.samples == 3
        assert tracker.counters.malformed == 3
        latest = tracker.latest()
        assert latest is not None and latest.seq == 5 and latest.position_mm[0] == 2600.5
        assert tracker.counters.gaps == 2  # seq 2 and 4 never became samples
        assert (tracker.rate_hz, tracker.device_name) == (1000, "TEST")


async def test_over_long_line_is_one_malformed_line_and_the_stream_goes_on() -> None:
    script = [b"H 1 1000 TEST\n", b"S " + b"9" * 5000 + b"\n", GOOD + b"\n"]
    async with line_peer(script, chunk=100) as port, AT960Tracker(fast(port)) as tracker:
        await wait_for(lambda: tracker.counters.samples == 1)
        assert tracker.counters.malformed == 1


async def test_connect_refused_raises_tracker_error_naming_host_and_port() -> None:
    port = free_port()
    with pytest.raises(TrackerError, match=f"127.0.0.1:{port}"):
        async with AT960Tracker(fast(port)):
            pass


async def test_no_hello_times_out_after_connect_timeout() -> None:
    async with line_peer([]) as port:
        t0 = time.monotonic()
        with pytest.raises(TrackerError, match=f"127.0.0.1:{port}.*0.3 s"):
            async with AT960Tracker(fast(port, connect_timeout_s=0.3)):
                pass
        assert 0.25 < time.monotonic() - t0 < 1.5


async def test_unknown_protocol_version_is_refused() -> None:
    async with line_peer([b"H 2 1000 FUTURE\n"]) as port:
        with pytest.raises(TrackerError, match="version 2"):
            async with AT960Tracker(fast(port)):
                pass


# -- against the simulated AT960 -------------------------------------------------------------------


def sim(port: int = 0, **kw: Any) -> AT960Server:
    pose = static_pose_source((2500.0, -150.0, 800.0, 0, 0, 0))
    return AT960Server(pose, AT960ServerConfig(port=port, **kw))


async def test_streams_at_1khz_by_its_own_stamps_with_no_sample_lost() -> None:
    """Event counts, not a rate: 300 samples in sequence, each stamped 1 ms after the last by the
    tracker's clock.  The live rate and sample age on this machine are benchmark figures."""
    async with sim() as srv, AT960Tracker(fast(srv.port)) as tracker:
        await wait_for(lambda: tracker.counters.samples > 0)
        first = tracker.latest()
        assert first is not None
        await wait_for(
            lambda: (s := tracker.latest()) is not None and s.seq >= first.seq + 300, timeout_s=30.0
        )
        last = tracker.latest()
        assert last is not None and last.seq - first.seq >= 300
        assert last.t_tracker_s - first.t_tracker_s == pytest.approx((last.seq - first.seq) * 1e-3, abs=2e-6)
        assert tracker.counters.malformed == 0 and tracker.counters.gaps == 0
        assert abs(last.position_mm[0] - 2500.0) < 0.2


async def test_beam_break_is_status_not_silence() -> None:
    async with sim() as srv, AT960Tracker(fast(srv.port)) as tracker:
        await wait_for(lambda: tracker.counters.samples > 10)
        srv.beam_break(0.2)
        await wait_for(lambda: bool((s := tracker.latest()) and s.status & TrackerStatus.BEAM_BROKEN), 1.0)
        n0 = tracker.counters.samples
        await asyncio.sleep(0.05)
        s = tracker.latest()
        assert s is not None and s.status & TrackerStatus.BEAM_BROKEN and not s.status.usable
        assert tracker.counters.samples - n0 > 20  # still streaming during the break
        await wait_for(lambda: bool((s := tracker.latest()) and s.status.usable), 1.0)


async def test_server_gone_marks_disconnected_then_reconnects_when_it_returns() -> None:
    port = free_port()
    tracker = AT960Tracker(fast(port))
    async with AsyncExitStack() as stack:
        async with sim(port) as srv:
            await stack.enter_async_context(tracker)
            await wait_for(lambda: tracker.counters.samples > 10)
        # Server closed (leaving its block aborted every connection).
        await wait_for(lambda: not tracker.connected, 1.0)
        s = tracker.latest()
        assert s is not None
        age0 = s.age_s()
        await asyncio.sleep(0.1)
        assert tracker.latest() is s and s.age_s() > age0 + 0.09
        async with sim(port):
            await wait_for(lambda: tracker.connected, 2.0)
            n0 = tracker.counters.samples
            await wait_for(lambda: tracker.counters.samples > n0 + 10, 1.0)
        assert tracker.link.reconnects == 1
        assert tracker.link.outages == 1  # one outage, however many attempts failed in it
        assert srv.counters.clients_total == 1
    assert not tracker.connected


async def test_disconnect_command_and_silent_link_both_reconnect() -> None:
    async with sim() as srv, AT960Tracker(fast(srv.port, silence_timeout_s=0.1)) as tracker:
        await wait_for(lambda: tracker.counters.samples > 10)
        assert srv.command("disconnect") == "ok disconnect"
        await wait_for(lambda: tracker.link.reconnects == 1, 2.0)
        srv.dropout(0.05)  # shorter than the silence limit: seq gap, no reconnect
        await asyncio.sleep(0.1)
        assert tracker.link.reconnects == 1 and tracker.counters.gaps >= 40
        srv.dropout(0.5)  # longer: the link is presumed dead and reopened
        await wait_for(lambda: not tracker.connected, 1.0)
        await wait_for(lambda: tracker.connected and tracker.link.reconnects >= 2, 2.0)
