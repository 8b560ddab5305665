"""AdsTracker against AdsPeer: a real ADS/TCP peer (pyads.testserver) over loopback."""

from __future__ import annotations

import asyncio
import socket
import struct
import time
from collections.abc import Callable
from contextlib import AsyncExitStack
from typing import Any

import pyads
import pytest

from rtctl.configcheck import validated
from rtctl.drivers.ads_tracker import SAMPLE_LAYOUT, AdsTracker, AdsTrackerConfig
from rtctl.drivers.tracker import TrackerStatus
from rtctl.errors import AdsError, ConfigError, TrackerError
from rtctl.sim.ads_peer import AdsPeer, AdsPeerConfig
from rtctl.sim.tracker_model import static_pose_source

POSE = (2500.0, -150.0, 800.0, 0.0, 0.0, 0.0)


async def wait_for(pred: Callable[[], bool], timeout_s: float = 3.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        await asyncio.sleep(0.005)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def peer(port: int = 0) -> AdsPeer:
    return AdsPeer(static_pose_source(POSE), AdsPeerConfig(port=port))


def fast(port: int, **kw: Any) -> AdsTrackerConfig:
    base: dict[str, Any] = dict(tcp_port=port, timeout_s=0.1, connect_timeout_s=1.0, reconnect_min_s=0.02)
    base.update(kw)
    return AdsTrackerConfig(**base)


def test_layout_is_80_bytes_as_documented() -> None:
    assert SAMPLE_LAYOUT.size == 80


def test_config_rejects_bad_values_naming_the_field() -> None:
    with pytest.raises(ConfigError, match=r"tracker\.ads\.ams_net_id: must look like .*'127\.0\.0\.1'"):
        validated(AdsTrackerConfig(ams_net_id="127.0.0.1"), prefix="tracker.ads")
    with pytest.raises(ConfigError, match=r"tracker\.ads\.poll_period_s: must be > 0 \(got 0\.0\)"):
        validated(AdsTrackerConfig(poll_period_s=0.0), prefix="tracker.ads")


async def test_samples_arrive_from_plc_variables_off_the_loop() -> None:
    async with peer() as plc, AdsTracker(fast(plc.port)) as tracker:
        assert tracker.connected
        await wait_for(lambda: tracker.counters.samples > 0)
        # Block the loop: the worker thread goes on reading, so samples stamped meanwhile arrive.
        stamps: list[float] = []
        tracker.on_sample = lambda s: stamps.append(s.t_rx_mono_s)
        t0 = time.monotonic()
        time.sleep(0.05)
        t1 = time.monotonic()
        await wait_for(lambda: bool(stamps) and stamps[-1] > t1)
        assert sum(t0 < t < t1 for t in stamps) >= 5
        n0 = tracker.counters.samples
        ticks = 0
        # The loop keeps turning while the worker polls (event counts: the poll rate on this
        # machine is a benchmark figure, not a test's).
        while tracker.counters.samples < n0 + 100:
            await asyncio.sleep(0.001)
            ticks += 1
            assert ticks < 30_000, "no samples from the PLC"
        assert ticks >= 10  # the loop ran in between: the polls are not on it
        s = tracker.latest()
        assert s is not None and s.status is TrackerStatus.OK and s.age_s() < 0.01
        assert all(abs(a - b) < 0.2 for a, b in zip(s.position_mm, POSE[:3], strict=True))
        assert tracker.counters.malformed == 0
    assert not tracker.connected


@pytest.mark.parametrize(
    ("fault", "expected", "usable"),
    [
        ("beam_break", TrackerStatus.BEAM_BROKEN, False),
        ("not_ready", TrackerStatus.NOT_READY, False),
        ("speed_warning", TrackerStatus.SPEED_WARNING, True),
        ("invalid_6d", TrackerStatus.INVALID_6D, False),
    ],
)
async def test_status_bits_map(fault: str, expected: TrackerStatus, usable: bool) -> None:
    async with peer() as plc, AdsTracker(fast(plc.port)) as tracker:
        await wait_for(lambda: tracker.counters.samples > 5)
        assert plc.command(f"{fault} 0.2").startswith("ok")
        await wait_for(lambda: bool((s := tracker.latest()) and s.status == expected), 1.0)
        s = tracker.latest()
        assert s is not None and s.status.usable is usable
        await wait_for(lambda: bool((s := tracker.latest()) and s.status is TrackerStatus.OK), 1.0)


async def test_server_gone_marks_disconnected_age_grows_then_reconnects() -> None:
    port = free_port()
    tracker = AdsTracker(fast(port))
    async with AsyncExitStack() as stack:
        async with peer(port):
            await stack.enter_async_context(tracker)
            await wait_for(lambda: tracker.counters.samples > 10)
        await wait_for(lambda: not tracker.connected, 1.0)
        s = tracker.latest()
        assert s is not None
        age0 = s.age_s()
        await asyncio.sleep(0.1)
        assert tracker.latest() is s and s.age_s() > age0 + 0.09
        async with peer(port):
            await wait_for(lambda: tracker.connected, 2.0)
            n0 = tracker.counters.samples
            await wait_for(lambda: tracker.counters.samples > n0 + 10, 1.0)
        assert tracker.link.reconnects == 1 and tracker.link.outages == 1


async def test_dropout_means_no_new_samples_so_the_age_grows() -> None:
    async with peer() as plc, AdsTracker(fast(plc.port)) as tracker:
        await wait_for(lambda: tracker.counters.samples > 5)
        plc.dropout(0.15)
        await asyncio.sleep(0.1)
        s = tracker.latest()
        assert s is not None and s.age_s() > 0.08 and tracker.connected
        await wait_for(lambda: bool((s := tracker.latest()) and s.age_s() < 0.01), 1.0)
        assert tracker.counters.gaps >= 100


@pytest.mark.parametrize(
    ("values", "why"),
    [
        ((10**9 + 7, 1000, float("nan"), 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0, 0), "non-finite"),
        ((10**9 + 8, 1000, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0), "unit"),
        ((10**9 + 9, 1000, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0x100, 0), "reserved"),
    ],
)
async def test_bad_plc_values_are_counted_and_not_published(values: tuple[Any, ...], why: str) -> None:
    async with peer() as plc, AdsTracker(fast(plc.port)) as tracker:
        await wait_for(lambda: tracker.counters.samples > 5)
        good = tracker.latest()
        plc.set_raw_sample(struct.pack("<QQ7dII", *values))
        await wait_for(lambda: tracker.counters.malformed == 1, 1.0)
        await asyncio.sleep(0.02)
        assert tracker.counters.malformed == 1  # counted once, not once per poll
        latest = tracker.latest()
        assert latest is not None and latest.seq != values[0] and good is not None and latest.seq >= good.seq
        plc.set_raw_sample(None)
        n0 = tracker.counters.samples
        await wait_for(lambda: tracker.counters.samples > n0 + 5, 1.0)


async def test_publish_state_writes_plc_variables_newest_wins() -> None:
    async with peer() as plc, AdsTracker(fast(plc.port)) as tracker:
        tracker.publish_state({"GVL_Rtctl.nState": 1, "GVL_Rtctl.fErrNorm_mm": 0.25})
        tracker.publish_state({"GVL_Rtctl.nState": 2, "GVL_Rtctl.bTrackerOk": True})
        await wait_for(lambda: tracker.state_counters.writes >= 3, 1.0)
        assert plc.state("GVL_Rtctl.nState") == 2
        assert plc.state("GVL_Rtctl.fErrNorm_mm") == 0.25
        assert plc.state("GVL_Rtctl.bTrackerOk") is True
        assert tracker.state_counters.writes == 3  # the superseded nState=1 was never written
        tracker.publish_state({"GVL_Rtctl.missing": 1})
        await wait_for(lambda: tracker.state_counters.errors == 1, 1.0)
        n0 = tracker.counters.samples
        await wait_for(lambda: tracker.counters.samples > n0 + 5, 1.0)  # stream unaffected
        with pytest.raises(TypeError, match=r"GVL_Rtctl\.nState"):
            tracker.publish_state({"GVL_Rtctl.nState": "two"})


async def test_no_plc_raises_ads_error_from_the_pyads_error() -> None:
    port = free_port()
    with pytest.raises(AdsError, match=f"127.0.0.1:{port}") as info:
        async with AdsTracker(fast(port)):
            pass
    assert isinstance(info.value.__cause__, pyads.ADSError)
    assert isinstance(info.value, TrackerError)  # one kind for "no tracker", over ADS or TCP


async def test_unknown_sample_symbol_raises_ads_error_naming_it() -> None:
    async with peer() as plc:
        with pytest.raises(AdsError, match=r"GVL_Other\.stSample.*symbol not found"):
            async with AdsTracker(fast(plc.port, sample_var="GVL_Other.stSample")):
                pass
