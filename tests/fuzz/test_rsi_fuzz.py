"""RSI bad input, by property: the parser only ever raises ProtocolError, and through the link
every robot datagram with a readable IPOC is answered exactly once (with that IPOC), one without
is counted and never answered, and a bad one never becomes motion.

The link is driven through ``RsiLink._on_datagram`` with a fake transport (no sockets, no timing),
behind a real :class:`Controller` that is RUNNING the thesis path open-loop, so a packet that
slipped through as "valid" would show up as an increment in the reply.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from rtctl.drivers.rsi import RsiLink, builder_for
from rtctl.drivers.rsi_protocol import (
    CART,
    JOINT,
    RobotPacket,
    extract_ipoc,
    fast_head,
    fast_packet,
    parse_fast,
    parse_full,
    parse_robot,
)
from rtctl.errors import ProtocolError
from rtctl.examples import thesis_cut_path
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller
from rtctl.runtime.prepared import ReplyPreparer
from rtctl.runtime.rsi_session import MIN_SESSION_CYCLES
from rtctl.runtime.safety import State

from .strategies import WEIRD_NUMBERS, finite, mutated

ROBOT = ("127.0.0.1", 50000)
FOREIGN = ("127.0.0.2", 50000)
START = (1470.0, -25.0, 830.0, 0.0, 0.0, 180.0)


def rob(
    ipoc: int,
    rist: tuple[float, ...] = START,
    rsol: tuple[float, ...] | None = None,
    q: tuple[float, ...] = (0.0, -90.0, 90.0, 0.0, 45.0, 0.0),
    delay: int = 0,
    type_attr: str = "TYPE",
) -> bytes:
    """A datagram in the emulator's (and KUKA's example config's) exact shape."""

    def el(name: str, keys: tuple[str, ...], vals: tuple[float, ...]) -> str:
        return f"<{name} " + " ".join(f'{k}="{v:.4f}"' for k, v in zip(keys, vals, strict=True)) + " />"

    return (
        f'<Rob {type_attr}="KUKA">'
        + el("RIst", CART, rist)
        + el("RSol", CART, rsol or rist)
        + el("AIPos", JOINT, q)
        + el("ASPos", JOINT, q)
        + f'<Delay D="{delay}" /><IPOC>{ipoc}</IPOC></Rob>'
    ).encode("ascii")


@st.composite
def valid_packets(draw: st.DrawFn) -> bytes:
    pose = tuple(draw(finite) for _ in range(6))
    q = tuple(draw(finite) for _ in range(6))
    return rob(
        draw(st.integers(0, 2**62)),
        pose,
        q=q,
        delay=draw(st.integers(0, 10**6)),
        type_attr=draw(st.sampled_from(("TYPE", "Type"))),
    )


@st.composite
def reordered_packets(draw: st.DrawFn) -> bytes:
    """Valid for the full parser: any element order, extras, either root spelling."""
    parts = [
        '<RIst X="1" Y="2" Z="3" A="0" B="0" C="180"/>',
        f'<Delay D="{draw(st.integers(0, 99))}"/>',
        f"<IPOC>{draw(st.integers(0, 2**40))}</IPOC>",
        '<EIPos E1="0" E2="0" E3="0" E4="0" E5="0" E6="0"/>',
        "<ProgStatus R='1'/>",
        "<Tech C11='0'/>",
    ]
    parts = draw(st.permutations(parts))
    root = draw(st.sampled_from(("TYPE", "Type")))
    return (f'<Rob {root}="KUKA">' + "".join(parts) + "</Rob>").encode()


def check_packet(pkt: RobotPacket) -> None:
    """What a parsed packet promises the controller: an integer IPOC and finite numbers."""
    assert isinstance(pkt.ipoc, int) and 0 <= pkt.ipoc < 2**63
    for pose in (pkt.rist, pkt.rsol, pkt.aipos, pkt.aspos):
        if pose is not None:
            assert len(pose) == 6 and all(math.isfinite(v) for v in pose)
    assert pkt.delay is None or (isinstance(pkt.delay, int) and pkt.delay >= 0)


def parse_or_protocol_error(data: bytes) -> RobotPacket | None:
    try:
        pkt = parse_robot(data)
    except ProtocolError:
        return None
    check_packet(pkt)
    return pkt


# ---------------------------------------------------------------------------- the parser


@given(st.binary(max_size=3000))
def test_random_bytes_parse_or_raise_protocol_error(data: bytes) -> None:
    parse_or_protocol_error(data)
    ipoc = extract_ipoc(data)
    assert ipoc is None or ipoc >= 0


@given(st.one_of(valid_packets(), reordered_packets()).flatmap(lambda d: mutated(d)))
@example(rob(8)[:-10])
@example(rob(8).replace(b'X="1470.0000"', b'X="nan"'))
@example(rob(8).replace(b"<IPOC>8", b"<IPOC>-8"))
def test_mutated_packets_parse_or_raise_protocol_error(data: bytes) -> None:
    parse_or_protocol_error(data)


@given(st.one_of(valid_packets(), reordered_packets()).flatmap(lambda d: mutated(d)))
@example(rob(8).replace(b'X="1470.0000"', b'X="9999999999999999.9e99"'))
def test_a_datagram_the_hot_path_accepts_is_valid_whole(data: bytes) -> None:
    """The link sends a prepared reply once ``fast_head`` accepts a datagram and reads its numbers
    only after: so whatever it accepts must be a whole valid packet, the full parser's too."""
    try:
        head = fast_head(data)
    except ProtocolError:
        return
    if head is None:
        return
    pkt = fast_packet(head)
    check_packet(pkt)
    assert pkt == parse_full(data)


@given(valid_packets())
def test_valid_packets_take_the_fast_path_and_agree_with_the_full_parser(data: bytes) -> None:
    fast = parse_fast(data)
    assert fast is not None
    assert fast == parse_full(data)
    check_packet(fast)


@given(reordered_packets())
def test_reordered_packets_parse_by_name(data: bytes) -> None:
    pkt = parse_robot(data)
    assert pkt.rist == (1.0, 2.0, 3.0, 0.0, 0.0, 180.0)


@given(st.sampled_from(WEIRD_NUMBERS), st.sampled_from(("ipoc", "delay", "rist")))
def test_weird_numbers_in_each_field_parse_or_raise_protocol_error(tok: str, where: str) -> None:
    base = rob(1000).decode()
    if where == "ipoc":
        text = base.replace("<IPOC>1000<", f"<IPOC>{tok}<")
    elif where == "delay":
        text = base.replace('D="0"', f'D="{tok}"')
    else:
        text = base.replace('Y="-25.0000"', f'Y="{tok}"')
    data = text.encode("utf-8")
    parse_or_protocol_error(data)
    # The full parser must hold the same contract on its own (it is the fallback for every cell
    # whose element set differs from the fast path's).
    try:
        check_packet(parse_full(data))
    except ProtocolError:
        pass


# ---------------------------------------------------------------------------- the link


class FakeTransport:
    """Stands in for the datagram transport: records what would have been sent."""

    def __init__(self) -> None:
        self.sent: list[tuple[bytes, tuple[str, int]]] = []

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sent.append((data, addr))

    def get_extra_info(self, name: str) -> object:
        return ("127.0.0.1", 49152) if name == "sockname" else None

    def close(self) -> None:
        pass


def reply_correction(reply: bytes) -> tuple[int, list[float]]:
    """IPOC and RKorr values of a ``<Sen>`` reply, read the way the robot reads them."""
    from rtctl.sim.krc4 import _parse_reply

    parsed = _parse_reply(reply, "RKorr", CART)
    assert parsed is not None, reply
    return parsed


class Timer:
    """The event loop's ``call_later`` for the preparer: each callback runs when fired."""

    class Handle:
        def __init__(self, fn: Callable[[], None]) -> None:
            self.fn, self.cancelled = fn, False

        def cancel(self) -> None:
            self.cancelled = True

    def __init__(self) -> None:
        self.due: list[Timer.Handle] = []

    def __call__(self, _delay_s: float, fn: Callable[[], None]) -> Timer.Handle:
        h = Timer.Handle(fn)
        self.due.append(h)
        return h

    def fire(self) -> None:
        due, self.due = self.due, []
        for h in due:
            if not h.cancelled:
                h.fn()


def running_link() -> tuple[RsiLink, Controller, FakeTransport, list[int], Timer]:
    """A link whose controller is RUNNING the thesis path open-loop, robot at START, with each
    reply prepared before its packet as the daemon does (rtctl/runtime/prepared.py)."""
    cfg = Config()
    cfg = replace(
        cfg,
        control=replace(cfg.control, feedback=False, feed_scale=5.0),
        robot=replace(cfg.robot, model="none"),
        recorder=replace(cfg.recorder, enabled=False),
    )
    ctl = Controller(cfg, None)
    builder = builder_for("ImFree", "cartesian", "RKorr", "AK", False, None)
    timer = Timer()
    prep = ReplyPreparer(ctl, builder, 1.0, timer)  # reply-first at its 1 ms lead  # type: ignore[arg-type]
    link = RsiLink("127.0.0.1", 0, ROBOT[0], prep, builder, max_datagram_bytes=cfg.rsi.max_datagram_bytes)
    tr = FakeTransport()
    link._transport = tr  # type: ignore[assignment,unused-ignore]
    # Loaded and armed first: start then follows the session's last packet at once, well inside
    # the robot's silence limit (SILENCE_S) even on a stalled host.
    ctl.load_path(thesis_cut_path())
    ctl.command("arm")
    ipoc = 1000
    for _ in range(MIN_SESSION_CYCLES):  # a steady RSI session: motion may start
        timer.fire()
        link._on_datagram(rob(ipoc), ROBOT)
        ipoc += 4
    # All but the session's first are prepared; the packets come back to back here, in real time,
    # so a stall of the test machine over 6 ms between two makes that one "stale" (computed on
    # arrival instead): either way it is answered, which is what this test is about.
    assert prep.counts["prepared"] > 0
    assert prep.counts["prepared"] + prep.counts["stale"] == MIN_SESSION_CYCLES - 1
    ctl.command("start")
    assert ctl.state is State.RUNNING
    return link, ctl, tr, [ipoc], timer


@given(
    st.lists(st.sampled_from(("good", "good", "bad", "bad", "random", "foreign")), max_size=40),
    st.data(),
)
def test_one_answer_per_readable_ipoc_and_bad_ones_never_move_the_robot(
    kinds: list[str], data: st.DataObject
) -> None:
    link, ctl, tr, next_ipoc, timer = running_link()
    commanded = np.array(START)
    step_mm, step_deg = ctl.cfg.limits.step_mm, ctl.cfg.limits.step_deg
    for kind in kinds:
        n_sent, c0 = len(tr.sent), link.counters
        malformed0, foreign0, no_ipoc0 = c0.malformed, c0.foreign, c0.no_ipoc
        # "bad" breaks the packet the robot would have sent this cycle, so a mutation that still
        # parses reaches a controller that is really mid-path, not one a stale IPOC already faulted.
        good = rob(next_ipoc[0], tuple(commanded))
        if kind == "bad":
            dgram = data.draw(mutated(good), label="bad")
        elif kind == "random":
            dgram = data.draw(st.binary(max_size=2100), label="random")
        else:
            dgram = good
        if kind in ("good", "bad"):
            next_ipoc[0] += 4
        addr = FOREIGN if kind == "foreign" else ROBOT
        timer.fire()  # the reply to the expected packet is prepared before anything arrives
        link._on_datagram(dgram, addr)
        if kind == "foreign":
            assert len(tr.sent) == n_sent, "a foreign datagram was answered"
            assert link.counters.foreign == foreign0 + 1
            continue
        parsed = parse_or_protocol_error(dgram) if len(dgram) <= ctl.cfg.rsi.max_datagram_bytes else None
        ipoc_in = parsed.ipoc if parsed is not None else extract_ipoc(dgram)
        if ipoc_in is None:
            assert len(tr.sent) == n_sent, f"answered a datagram with no IPOC: {dgram[:80]!r}"
            assert link.counters.no_ipoc == no_ipoc0 + 1
            continue
        assert len(tr.sent) == n_sent + 1, f"robot packet not answered exactly once: {dgram[:80]!r}"
        assert link.counters.no_ipoc == no_ipoc0
        reply, to = tr.sent[-1]
        assert to == ROBOT
        ipoc_out, corr = reply_correction(reply)
        assert ipoc_out == ipoc_in  # the robot matches the answer to its cycle by this
        # Never more than one step per cycle, whatever came in.
        assert all(abs(v) <= step_mm + 1e-9 for v in corr[:3]), corr
        assert all(abs(v) <= step_deg + 1e-9 for v in corr[3:]), corr
        if link.counters.malformed > malformed0:
            assert corr == [0.0] * 6, f"a malformed datagram produced motion: {dgram[:80]!r}"
        commanded = commanded + np.array(corr)
    assert link.counters.handler_errors == 0


def test_a_foreign_flood_is_counted_and_never_answered(caplog: pytest.LogCaptureFixture) -> None:
    link, _ctl, tr, _, _timer = running_link()
    n0 = len(tr.sent)
    now_s = [0.0]
    link.throttle.clock = lambda: now_s[0]
    for i in range(5000):  # 5000 datagrams in 2.5 s of the link's clock
        link._on_datagram(rob(2000 + 4 * i), (f"10.0.{i % 250}.{i % 7}", 49152))
        now_s[0] += 0.0005
    assert len(tr.sent) == n0
    assert link.counters.foreign == 5000
    # Rate-limited logging: a flood is not a log storm, one line a second.
    assert len([r for r in caplog.records if "ignored datagram" in r.getMessage()]) == 3


# ---------------------------------------------------------------------------- regressions
# Found by the properties above: Unicode digits passed str.isdigit() and then failed int(), and a
# 5000-digit IPOC hit int()'s digit limit; both escaped the parser as ValueError.


def test_superscript_digit_ipoc_is_a_protocol_error() -> None:
    with pytest.raises(ProtocolError, match="IPOC is not a non-negative integer"):
        parse_robot('<Rob TYPE="KUKA"><IPOC>²</IPOC></Rob>'.encode())


def test_superscript_digit_delay_is_a_protocol_error() -> None:
    with pytest.raises(ProtocolError, match="Delay"):
        parse_robot('<Rob TYPE="KUKA"><Delay D="¹"/><IPOC>4</IPOC></Rob>'.encode())


@pytest.mark.parametrize("digits", [21, 5000])
def test_overlong_ipoc_is_a_protocol_error(digits: int) -> None:
    with pytest.raises(ProtocolError, match="IPOC"):
        parse_robot(rob(8).replace(b"<IPOC>8", b"<IPOC>" + b"9" * digits))


@pytest.mark.parametrize("parse", [parse_fast, parse_full])
def test_ipoc_beyond_63_bits_is_out_of_range(parse: Callable[[bytes], object]) -> None:
    with pytest.raises(ProtocolError, match="out of range"):
        parse(rob(2**63))


def test_superscript_ipoc_from_the_robot_is_counted_and_not_answered() -> None:
    """No IPOC that the robot's own rule would read: any answer would carry a made-up one."""
    link, _ctl, tr, _, _timer = running_link()
    n0, malformed0 = len(tr.sent), link.counters.malformed
    link._on_datagram('<Rob TYPE="KUKA"><IPOC>²</IPOC></Rob>'.encode(), ROBOT)
    assert len(tr.sent) == n0
    assert link.counters.malformed == malformed0 + 1 and link.counters.no_ipoc == 1


def test_a_bad_packet_with_a_readable_ipoc_is_answered_with_hold_and_that_ipoc() -> None:
    link, _ctl, tr, next_ipoc, _timer = running_link()
    n0 = len(tr.sent)
    link._on_datagram(rob(next_ipoc[0]).replace(b'X="1470.0000"', b'X="nan"'), ROBOT)
    assert len(tr.sent) == n0 + 1
    assert reply_correction(tr.sent[-1][0]) == (next_ipoc[0], [0.0] * 6)


@pytest.mark.parametrize("which", ["fast_head", "parse_full"])
def test_a_parser_bug_still_answers_the_robot_with_hold(monkeypatch: pytest.MonkeyPatch, which: str) -> None:
    """Whatever either parser raises, nothing escapes the datagram callback: the robot is answered."""
    import rtctl.drivers.rsi as rsi

    def broken(_data: bytes) -> RobotPacket:
        raise IndexError("a bug")

    link, _ctl, tr, _, _timer = running_link()
    if which == "parse_full":  # the hot path declines the shape, so the full parser is the one that fails
        monkeypatch.setattr(rsi, "fast_head", lambda _data: None)
    monkeypatch.setattr(rsi, which, broken)
    n0, malformed0 = len(tr.sent), link.counters.malformed
    link._on_datagram(rob(1004), ROBOT)
    assert len(tr.sent) == n0 + 1
    assert link.counters.malformed == malformed0 + 1
    ipoc, corr = reply_correction(tr.sent[-1][0])
    assert ipoc == 1004 and corr == [0.0] * 6
