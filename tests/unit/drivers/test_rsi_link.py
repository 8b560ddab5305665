"""The RSI UDP endpoint over loopback: who is obeyed, and one answer per robot packet.

Every test that takes the ``link`` fixture runs twice: with the event loop reading the socket,
and with the wire process (drivers/rsi_wire.py) reading it and forwarding what it does not answer
(here, everything: nothing is offered to it), which must not change what the robot gets.
"""

from __future__ import annotations

import asyncio
import socket
import sys

import pytest

from rtctl.drivers.rsi import RsiLink, builder_for
from rtctl.drivers.rsi_protocol import RobotPacket

WIRE = (sys.executable, "-m", "rtctl.drivers.rsi_wire")  # the wire process, without real-time settings
GOOD = b'<Rob TYPE="KUKA"><RIst X="1" Y="2" Z="3" A="0" B="0" C="180"/><IPOC>{}</IPOC></Rob>'


class Handler:
    def __init__(self) -> None:
        self.packets: list[RobotPacket] = []

    def __call__(self, pkt: RobotPacket, _t: int) -> tuple[float, ...]:
        self.packets.append(pkt)
        return (0.01, 0.0, 0.0, 0.0, 0.0, 0.0)


def sender(host: str) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, 0))
    s.setblocking(False)
    return s


async def exchange(s: socket.socket, port: int, data: bytes, timeout_s: float = 0.5) -> bytes | None:
    loop = asyncio.get_running_loop()
    s.sendto(data, ("127.0.0.1", port))
    try:
        return await asyncio.wait_for(loop.sock_recv(s, 4096), timeout_s)
    except TimeoutError:
        return None


@pytest.fixture(params=["loop", "wire"])
async def link(request: pytest.FixtureRequest) -> RsiLink:
    h = Handler()
    lk = RsiLink(
        "127.0.0.1",
        0,
        "127.0.0.1",
        h,
        lambda: (0.0,) * 6,
        builder_for("ImFree", "cartesian", "RKorr", "AK", False, None),
        max_datagram_bytes=512,
        wire_command=WIRE if request.param == "wire" else None,
    )
    async with lk:
        assert lk.wire_state == ("process" if request.param == "wire" else "off")
        yield lk  # type: ignore[misc]


async def test_robot_packet_gets_the_cycle_reply_with_its_ipoc(link: RsiLink) -> None:
    s = sender("127.0.0.1")
    reply = await exchange(s, link.bound_port, GOOD.replace(b"{}", b"4711"))
    assert reply is not None and b"<IPOC>4711</IPOC>" in reply and b'X="0.01000"' in reply
    assert link.counters.replied == 1


async def test_packets_from_another_address_are_ignored_and_counted(link: RsiLink) -> None:
    s = sender("127.0.0.2")  # all of 127/8 is loopback on Linux
    assert await exchange(s, link.bound_port, GOOD.replace(b"{}", b"1"), timeout_s=0.2) is None
    assert link.counters.foreign == 1
    assert link.handler.packets == []  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    "data",
    [
        b"<Rob TYPE='KUKA'><IPOC>9</IPOC>",  # truncated XML
        b'<Rob TYPE="KUKA"><RIst X="nan" Y="0" Z="0" A="0" B="0" C="0"/><IPOC>9</IPOC></Rob>',
        b"<Rob>" + b" " * 600 + b"<IPOC>9</IPOC></Rob>",  # oversized
    ],
)
async def test_malformed_robot_packets_are_answered_with_hold(link: RsiLink, data: bytes) -> None:
    s = sender("127.0.0.1")
    reply = await exchange(s, link.bound_port, data)
    assert reply is not None and b"<IPOC>9</IPOC>" in reply
    assert b'X="0.00000"' in reply  # the hold correction, never the handler's motion
    assert link.handler.packets == []  # type: ignore[attr-defined]
    assert link.counters.malformed == 1


async def test_a_failing_cycle_still_answers_with_hold() -> None:
    def broken(_p: RobotPacket, _t: int) -> tuple[float, ...]:
        raise ZeroDivisionError("bug")

    lk = RsiLink(
        "127.0.0.1",
        0,
        "127.0.0.1",
        broken,
        lambda: (0.0,) * 6,
        builder_for("ImFree", "cartesian", "RKorr", "AK", False, None),
    )
    async with lk:
        reply = await exchange(sender("127.0.0.1"), lk.bound_port, GOOD.replace(b"{}", b"5"))
    assert reply is not None and b"<IPOC>5</IPOC>" in reply and b'X="0.00000"' in reply
    assert lk.counters.handler_errors == 1


@pytest.mark.parametrize(
    "data",
    [
        b"<Rob TYPE='KUKA'><IPOC>9",  # cut before the IPOC closes
        b'<Rob TYPE="KUKA"><IPOC>x</IPOC></Rob>',
        b"\x00\xff" * 40,
        b"<Rob>" + b" " * 600 + b"</Rob>",  # oversized, and no IPOC either
    ],
)
async def test_a_datagram_without_a_readable_ipoc_is_counted_and_not_answered(
    link: RsiLink, data: bytes
) -> None:
    s = sender("127.0.0.1")
    assert await exchange(s, link.bound_port, data, timeout_s=0.2) is None
    assert link.counters.no_ipoc == 1 and link.counters.malformed == 1
    assert link.counters.replied == 0
    # The next real packet is still answered: the unanswered one left nothing behind.
    reply = await exchange(s, link.bound_port, GOOD.replace(b"{}", b"13"))
    assert reply is not None and b"<IPOC>13</IPOC>" in reply
    assert link.counters.received == 2 and link.counters.replied == 1


async def test_a_flood_without_ipoc_logs_one_line_a_second(
    link: RsiLink, caplog: pytest.LogCaptureFixture
) -> None:
    now_s = [100.0]
    link.log_clock = lambda: now_s[0]
    for _ in range(200):  # 200 within 0.2 s of the link's clock: one line
        link._on_datagram(b"garbage", ("127.0.0.1", 50000))
        now_s[0] += 0.001
    assert link.counters.no_ipoc == 200
    assert len(caplog.records) == 1 and "readable IPOC" in caplog.records[0].getMessage()
    now_s[0] += 1.0  # a second later the flood is reported again
    link._on_datagram(b"garbage", ("127.0.0.1", 50000))
    assert len(caplog.records) == 2


async def test_the_rehearsal_runs_the_check_on_a_packet_the_check_accepted_and_changes_nothing(
    link: RsiLink, monkeypatch: pytest.MonkeyPatch
) -> None:
    import dataclasses

    from rtctl.drivers import rsi
    from rtctl.sim.krc4 import Krc4Config, Krc4Emulator
    from rtctl.sim.world import World

    checked: list[bytes] = []
    real = rsi.fast_head

    def spy(data: bytes) -> object:
        checked.append(data)
        return real(data)

    monkeypatch.setattr(rsi, "fast_head", spy)
    link.rehearse()
    assert checked == []  # nothing received yet: nothing to rehearse on
    robot = Krc4Emulator(Krc4Config(), World())
    bad, good, later = robot._packet(2**63), robot._packet(4711), robot._packet(4715)  # IPOC out of range
    link.max_datagram_bytes = 2048
    s = sender("127.0.0.1")
    await exchange(s, link.bound_port, bad, timeout_s=0.2)
    assert link.counters.malformed == 1
    checked.clear()
    link.rehearse()
    assert checked == []  # the refused one is not rehearsed on
    for data in (good, later):
        assert await exchange(s, link.bound_port, data) is not None
    before = dataclasses.asdict(link.counters)
    checked.clear()
    link.rehearse()
    assert checked == [good]  # the first the check accepted, kept (not one datagram a cycle)
    assert dataclasses.asdict(link.counters) == before
