"""The RSI UDP endpoint over loopback: who is obeyed, and one answer per robot packet."""

from __future__ import annotations

import asyncio
import socket

import pytest

from rtctl.drivers.rsi import RsiLink, builder_for
from rtctl.drivers.rsi_protocol import RobotPacket

GOOD = b'<Rob TYPE="KUKA"><RIst X="1" Y="2" Z="3" A="0" B="0" C="180"/><IPOC>{}</IPOC></Rob>'


class OnArrival:
    """Replies computed on arrival (nothing prepared): what the link is asked, recorded."""

    def __init__(self, broken: bool = False) -> None:
        self.packets: list[RobotPacket] = []  # computed on arrival
        self.watched: list[RobotPacket] = []  # answered by the reply watch, booked after
        self.booked: list[int] = []  # the IPOCs of both, in the order they were booked
        self.broken = broken

    def take(self, ipoc: int, delay: int | None, t_rx_ns: int) -> bytes | None:
        return None

    def committed(self, pkt: RobotPacket, t_rx_ns: int) -> None:
        raise AssertionError("nothing was taken")

    def compute(self, pkt: RobotPacket, _t: int) -> tuple[float, ...]:
        if self.broken:
            raise ZeroDivisionError("bug")
        self.packets.append(pkt)
        self.booked.append(pkt.ipoc)
        return (0.01, 0.0, 0.0, 0.0, 0.0, 0.0)

    def hold(self) -> tuple[float, ...]:
        return (0.0,) * 6

    def stop(self) -> bool:
        return False

    def held(self, pkt: RobotPacket, t_rx_ns: int, t_tx_ns: int) -> None:
        self.watched.append(pkt)
        self.booked.append(pkt.ipoc)

    def after_reply(self) -> None:
        pass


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


@pytest.fixture
async def link() -> RsiLink:
    lk = RsiLink(
        "127.0.0.1",
        0,
        "127.0.0.1",
        OnArrival(),
        builder_for("ImFree", "cartesian", "RKorr", "AK", False, None),
        max_datagram_bytes=512,
    )
    async with lk:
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
    assert link.replies.packets == []  # type: ignore[attr-defined]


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
    assert link.replies.packets == []  # type: ignore[attr-defined]
    assert link.counters.malformed == 1


async def test_a_failing_cycle_still_answers_with_hold() -> None:
    lk = RsiLink(
        "127.0.0.1",
        0,
        "127.0.0.1",
        OnArrival(broken=True),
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
    link.throttle.clock = lambda: now_s[0]
    for _ in range(200):  # 200 within 0.2 s of the link's clock: one line
        link._on_datagram(b"garbage", ("127.0.0.1", 50000))
        now_s[0] += 0.001
    assert link.counters.no_ipoc == 200
    assert len(caplog.records) == 1 and "readable IPOC" in caplog.records[0].getMessage()
    now_s[0] += 1.0  # a second later the flood is reported again
    link._on_datagram(b"garbage", ("127.0.0.1", 50000))
    assert len(caplog.records) == 2
