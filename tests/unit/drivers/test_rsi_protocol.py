"""RSI message parsing and reply building."""

from __future__ import annotations

import math

import pytest

from rtctl.drivers.rsi_protocol import (
    CART,
    JOINT,
    ReplyBuilder,
    extract_ipoc,
    fast_head,
    fast_packet,
    parse_full,
    parse_robot,
)
from rtctl.errors import ProtocolError

ROB = (
    '<Rob {attr}="KUKA"><RIst X="1500.5" Y="-11.7" Z="810.0" A="0.0" B="0.0" C="180.0"/>'
    '<RSol X="1500.4" Y="-11.7" Z="810.0" A="0.0" B="0.0" C="180.0"/>'
    '<AIPos A1="1.0" A2="-70.9" A3="122.1" A4="0.0" A5="38.8" A6="0.0"/>'
    '<ASPos A1="1.0" A2="-70.9" A3="122.1" A4="0.0" A5="38.8" A6="0.0"/>'
    '<Delay D="3"/><IPOC>4711</IPOC></Rob>'
)


@pytest.mark.parametrize("attr", ["TYPE", "Type"])
def test_both_root_spellings_parse_to_the_same_packet(attr: str) -> None:
    pkt = parse_robot(ROB.format(attr=attr).encode())
    assert pkt.ipoc == 4711
    assert pkt.rist == (1500.5, -11.7, 810.0, 0.0, 0.0, 180.0)
    assert pkt.aipos is not None and pkt.aipos[1] == -70.9
    assert pkt.delay == 3


def test_fast_and_full_parser_agree() -> None:
    data = ROB.format(attr="TYPE").encode()
    assert parse_robot(data) == parse_full(data)


def test_the_hot_path_reads_ipoc_and_delay_and_the_rest_after() -> None:
    data = ROB.format(attr="TYPE").encode()
    head = fast_head(data)
    assert head is not None and head[:2] == (4711, 3)
    assert fast_packet(head) == parse_full(data)


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ('X="1500.5"', 'X="1.5e100"'),  # a three-digit exponent
        ('X="1500.5"', 'X="12345678901234567"'),  # 17 digits before the point
    ],
)
def test_a_number_beyond_the_fast_bounds_is_read_by_the_full_parser(old: str, new: str) -> None:
    """The fast pattern's bounds keep every number it takes finite; a finite number beyond them is
    not refused, it goes the full parser's way."""
    data = ROB.format(attr="TYPE").replace(old, new, 1).encode()
    assert fast_head(data) is None
    assert parse_robot(data).rist == (float(new[3:-1]), -11.7, 810.0, 0.0, 0.0, 180.0)


def test_an_overflowing_number_is_refused_by_both_paths() -> None:
    data = ROB.format(attr="TYPE").replace('X="1500.5"', 'X="1e999"', 1).encode()
    assert fast_head(data) is None
    with pytest.raises(ProtocolError, match="non-finite"):
        parse_robot(data)


def test_an_ipoc_beyond_its_range_is_refused_by_the_hot_path() -> None:
    data = ROB.format(attr="TYPE").replace("4711", str(2**63), 1).encode()
    with pytest.raises(ProtocolError, match="IPOC out of range"):
        fast_head(data)


def test_extra_and_reordered_elements_are_read_by_name() -> None:
    data = (
        b'<Rob Type="KUKA"><IPOC>12</IPOC><EIPos E1="0" E2="0"/><ProgStatus R="1"/>'
        b'<RIst X="1" Y="2" Z="3" A="4" B="5" C="6"/><OvPro R="100"/><Tech C11="0"/></Rob>'
    )
    pkt = parse_robot(data)
    assert pkt.ipoc == 12
    assert pkt.rist == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert pkt.rsol is None and pkt.delay is None


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        (b"<Rob TYPE='KUKA'><IPOC>1</IPOC>", "malformed XML"),
        (b"not xml at all", "malformed XML"),
        (b'<Rob TYPE="KUKA"><RIst X="1" Y="2" Z="3" A="4" B="5" C="6"/></Rob>', "missing <IPOC>"),
        (b'<Rob TYPE="KUKA"><IPOC>12a</IPOC></Rob>', "IPOC is not"),
        (b'<Rob TYPE="KUKA"><IPOC>-4</IPOC></Rob>', "IPOC is not"),
        (b'<Rob TYPE="KUKA"><RIst X="nan" Y="2" Z="3" A="4" B="5" C="6"/><IPOC>1</IPOC></Rob>', "non-finite"),
        (b'<Rob TYPE="KUKA"><RIst X="1" Y="inf" Z="3" A="4" B="5" C="6"/><IPOC>1</IPOC></Rob>', "non-finite"),
        (b'<Rob TYPE="KUKA"><RIst X="1" Y="2" Z="3" A="4" B="5"/><IPOC>1</IPOC></Rob>', "lacks attribute C"),
        (
            b'<Rob TYPE="KUKA"><RIst X="1,5" Y="2" Z="3" A="4" B="5" C="6"/><IPOC>1</IPOC></Rob>',
            "not a number",
        ),
        (b'<Sen Type="ImFree"><IPOC>1</IPOC></Sen>', "expected <Rob>"),
        (b'<Rob TYPE="KUKA"><Delay D="x"/><IPOC>1</IPOC></Rob>', "Delay"),
    ],
)
def test_malformed_packets_raise_protocol_error_naming_the_problem(data: bytes, needle: str) -> None:
    with pytest.raises(ProtocolError, match=needle):
        parse_robot(data)


def test_ipoc_of_a_broken_packet_can_still_be_echoed() -> None:
    assert extract_ipoc(b'<Rob TYPE="KUKA"><RIst X="nan"/><IPOC>77</IPOC></Rob>') == 77
    assert extract_ipoc(b"garbage") is None


def test_cartesian_reply_echoes_ipoc_and_correction() -> None:
    reply = ReplyBuilder("ImFree", "RKorr", CART).build(4711, (0.1, -0.2, 0.0, 0.0, 0.01, 0.0)).decode()
    assert reply.startswith('<Sen Type="ImFree">') and reply.endswith("<IPOC>4711</IPOC></Sen>")
    assert 'X="0.10000"' in reply and 'Y="-0.20000"' in reply and 'B="0.01000"' in reply


def test_joint_reply_with_stop_and_digital_out() -> None:
    b = ReplyBuilder("MySensor", "AK", JOINT, with_stop=True, digital_out="DiO")
    reply = b.build(8, (0.0, 0.001, 0, 0, 0, -0.001), stop=True, dout=5).decode()
    assert '<AK A1="0.00000" A2="0.00100"' in reply and 'A6="-0.00100"' in reply
    assert "<Stop>1</Stop>" in reply and "<DiO>5</DiO>" in reply and "<IPOC>8</IPOC>" in reply


def test_reply_builder_refuses_names_that_would_break_the_xml() -> None:
    with pytest.raises(ValueError, match="XML name"):
        ReplyBuilder('Im"Free')


def test_reply_values_are_finite_numbers() -> None:
    reply = ReplyBuilder().build(1, (1e-9, 0, 0, 0, 0, 0)).decode()
    x = float(reply.split('X="')[1].split('"')[0])
    assert math.isfinite(x)
