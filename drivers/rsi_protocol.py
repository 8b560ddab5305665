"""KUKA RSI Ethernet messages: parse the robot's ``<Rob>``, build the sensor's ``<Sen>``.

The robot sends, every IPO cycle, something like::

    <Rob TYPE="KUKA"><RIst X="1500.0" Y="0.0" Z="800.0" A="0.0" B="90.0" C="0.0"/>
    <RSol .../><AIPos A1=".." .. A6=".."/><ASPos .../><Delay D="0"/><IPOC>4711</IPOC></Rob>

and must get back, before the next cycle, ``<Sen Type="ImFree">…<IPOC>4711</IPOC></Sen>`` with the
same IPOC.  The element set follows the robot's RSI ethernet config, so elements are read by name
and unknown ones ignored; the root attribute is spelled ``Type`` or ``TYPE`` in the wild.

Two parsers: a strict fast path (one regex for the shape our defaults and most cells send, no
allocation beyond the match) and a full ElementTree fallback for anything else.  Both return the
same :class:`RobotPacket` or raise :class:`~rtctl.errors.ProtocolError` naming what is wrong.
NaN/inf values are rejected: a bad packet never becomes motion.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from rtctl.errors import ProtocolError

CART = ("X", "Y", "Z", "A", "B", "C")
JOINT = ("A1", "A2", "A3", "A4", "A5", "A6")

Pose6 = tuple[float, float, float, float, float, float]


@dataclass(frozen=True, slots=True)
class RobotPacket:
    """What one robot datagram says. Poses in mm/deg (base frame); joints in degrees."""

    ipoc: int
    rist: Pose6 | None = None  # actual Cartesian pose (robot's own kinematics)
    rsol: Pose6 | None = None  # commanded Cartesian pose incl. corrections
    aipos: Pose6 | None = None  # actual joint angles
    aspos: Pose6 | None = None  # commanded joint angles
    delay: int | None = None  # robot's count of late sensor replies


# A number the fast path takes has at most 16 digits before its point and an exponent of at most
# two digits, so every one it matches is finite as float() reads it (|x| < 1e16 * 1e99): a packet
# of the fast shape is valid once matched, and its 24 conversions can wait until the reply is sent
# (drivers/rsi.py).  A longer number is not an error: the full parser reads it, and refuses inf.
_NUMBER = r"-?[0-9]{1,16}(?:\.[0-9]*)?(?:[eE][-+]?[0-9]{1,2})?"
_NUM = rf"({_NUMBER})"
_S = r"[ \t\r\n]"  # XML's whitespace: \s would also take \v, \f and \x1c-\x1f, which XML refuses


def _pose_re(name: str, keys: tuple[str, ...], number: str) -> str:
    return rf"<{name}{_S}+" + rf"{_S}+".join(rf'{k}="{number}"' for k in keys) + rf"{_S}*/>{_S}*"


def _fast_re(number: str) -> re.Pattern[bytes]:
    return re.compile(
        (
            rf'{_S}*<Rob{_S}+(?:TYPE|Type)="[A-Za-z0-9_.-]*"{_S}*>{_S}*'
            + _pose_re("RIst", CART, number)
            + _pose_re("RSol", CART, number)
            + _pose_re("AIPos", JOINT, number)
            + _pose_re("ASPos", JOINT, number)
            + rf'<Delay{_S}+D="([0-9]{{1,20}})"{_S}*/>{_S}*<IPOC>([0-9]{{1,20}})</IPOC>{_S}*</Rob>{_S}*'
        ).encode("ascii")
    )


# The fast path: the element order of KUKA's own example config and of our emulator.  A bytes
# pattern, so the datagram is not decoded; strict enough that what it takes is well-formed XML
# that the full parser reads the same (tests/fuzz/test_rsi_fuzz.py).
_FAST = _fast_re(_NUM)
_IPOC_MAX = 2**63 - 1
# Integers on the wire (IPOC, Delay) are ASCII digits, at most 20 of them (2**64 has 20): not
# str.isdigit(), which also accepts "²" that int() then refuses, and a bound, so that int() never
# meets a number longer than its digit limit (4300) either.
_UINT = re.compile(r"[0-9]{1,20}")


def _uint(text: str, what: str) -> int:
    text = text.strip()
    if _UINT.fullmatch(text) is None:
        raise ProtocolError(f"{what} is not a non-negative integer: {text[:20]!r}")
    return int(text)


def _finite(values: list[float], where: str) -> Pose6:
    for v in values:
        if not math.isfinite(v):
            raise ProtocolError(f"{where}: non-finite value {v!r}")
    return (values[0], values[1], values[2], values[3], values[4], values[5])


FastHead = tuple[int, int, re.Match[bytes]]  # IPOC, Delay, and the match the rest is read from


def fast_head(data: bytes) -> FastHead | None:
    """The hot path's check: IPOC and Delay of a datagram of the fast path's exact shape, or None.

    A datagram it accepts is valid as a whole (see ``_NUM``); :func:`fast_packet` reads the rest.
    """
    m = _FAST.fullmatch(data)
    return None if m is None else (*_ipoc_delay(m), m)


def _ipoc_delay(m: re.Match[bytes]) -> tuple[int, int]:
    """The IPOC and Delay of a fast-shape match: its last two groups, in either pattern."""
    ipoc = int(m.group(m.re.groups))
    if ipoc > _IPOC_MAX:
        raise ProtocolError("IPOC out of range")
    return ipoc, int(m.group(m.re.groups - 1))


def fast_packet(head: FastHead) -> RobotPacket:
    """The whole packet of a datagram :func:`fast_head` accepted."""
    ipoc, delay, m = head
    g = [float(x) for x in m.groups()[:24]]
    return RobotPacket(
        ipoc,
        _finite(g[0:6], "RIst"),  # finite by the pattern; checked all the same, off the hot path
        _finite(g[6:12], "RSol"),
        _finite(g[12:18], "AIPos"),
        _finite(g[18:24], "ASPos"),
        delay,
    )


def parse_fast(data: bytes) -> RobotPacket | None:
    """The strict fast path; None when the datagram is not of that exact shape."""
    head = fast_head(data)
    return None if head is None else fast_packet(head)


def _pose(el: ET.Element | None, keys: tuple[str, ...], name: str) -> Pose6 | None:
    if el is None:
        return None
    vals = []
    for k in keys:
        raw = el.get(k)
        if raw is None:
            raise ProtocolError(f"<{name}> lacks attribute {k}")
        try:
            vals.append(float(raw))
        except ValueError:
            raise ProtocolError(f"<{name} {k}=...> is not a number: {raw[:20]!r}") from None
    return _finite(vals, name)


def parse_full(data: bytes) -> RobotPacket:
    """Full parser for any element set/order; raises ProtocolError for anything malformed."""
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise ProtocolError(f"malformed XML: {exc}") from None
    if root.tag != "Rob":
        raise ProtocolError(f"root element is <{root.tag[:20]}>, expected <Rob>")
    ipoc_el = root.find("IPOC")
    if ipoc_el is None or ipoc_el.text is None:
        raise ProtocolError("missing <IPOC>")
    ipoc = _uint(ipoc_el.text, "IPOC")
    if ipoc > _IPOC_MAX:
        raise ProtocolError("IPOC out of range")
    delay = None
    d_el = root.find("Delay")
    if d_el is not None:
        delay = _uint(d_el.get("D", ""), "<Delay D=...>")
    return RobotPacket(
        ipoc,
        _pose(root.find("RIst"), CART, "RIst"),
        _pose(root.find("RSol"), CART, "RSol"),
        _pose(root.find("AIPos"), JOINT, "AIPos"),
        _pose(root.find("ASPos"), JOINT, "ASPos"),
        delay,
    )


def parse_robot(data: bytes) -> RobotPacket:
    """Parse one robot datagram: fast path first, full parser as fallback."""
    pkt = parse_fast(data)
    return pkt if pkt is not None else parse_full(data)


_IPOC_ANYWHERE = re.compile(rb"<IPOC>\s*([0-9]{1,20})\s*</IPOC>")


def extract_ipoc(data: bytes) -> int | None:
    """The IPOC of a datagram that failed to parse, read by the parsers' own rule, or None.

    A packet whose IPOC can be read is answered (with "stay still"); one without is not, since a
    reply with a made-up IPOC could be taken by the robot as a later cycle's answer.

    >>> extract_ipoc(b'<Rob TYPE="KUKA"><RIst X="nan"/><IPOC> 4711 </IPOC></Rob>')
    4711
    >>> extract_ipoc(b'<Rob TYPE="KUKA"><IPOC>-8</IPOC></Rob>') is None
    True
    >>> extract_ipoc(b"<IPOC>" + str(2**63).encode() + b"</IPOC>") is None  # beyond the parsers' range
    True
    """
    m = _IPOC_ANYWHERE.search(data)
    if m is None:
        return None
    ipoc = int(m.group(1))
    return ipoc if ipoc <= _IPOC_MAX else None


class ReplyBuilder:
    """Preformatted ``<Sen>`` reply: one %-format per cycle, no XML library in the hot path.

    ``element``/``keys`` follow the robot's RECEIVE config: ``RKorr`` + X..C for Cartesian, or
    ``AK`` (or ``AKorr``) + A1..A6 for joint corrections.
    """

    def __init__(
        self,
        sentype: str = "ImFree",
        element: str = "RKorr",
        keys: tuple[str, ...] = CART,
        with_stop: bool = False,
        digital_out: str | None = None,
        estr: str | None = None,
    ) -> None:
        for name in (sentype, element, *keys, digital_out or "x"):
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
                raise ValueError(f"not a valid XML name for the RSI reply: {name!r}")
        attrs = " ".join(f'{k}="%.5f"' for k in keys)
        head = f'<Sen Type="{sentype}">'
        if estr:
            head += f"<EStr>{estr}</EStr>"
        body = f"<{element} {attrs} />"
        if with_stop:
            body += "<Stop>%d</Stop>"
        if digital_out:
            body += f"<{digital_out}>%d</{digital_out}>"
        self._template = head + body + "<IPOC>%d</IPOC></Sen>"
        self._with_stop = with_stop
        self._with_dout = digital_out is not None

    def build(
        self, ipoc: int, corr: tuple[float, ...] | list[float], stop: bool = False, dout: int = 0
    ) -> bytes:
        args: tuple[float | int, ...] = tuple(corr)
        if self._with_stop:
            args += (1 if stop else 0,)
        if self._with_dout:
            args += (dout,)
        return (self._template % (*args, ipoc)).encode("ascii")
