"""docs/rsi/: the shipped robot-side configs match the daemon's defaults, parser and emulator.

(Kept with the cycle benchmark's tests because both pin the wire format the robot speaks.)
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from rtctl.drivers.rsi_protocol import CART, JOINT, ReplyBuilder, parse_fast
from rtctl.runtime.config import RSI_DEFAULT_PORT, RsiConfig
from rtctl.sim.krc4 import Krc4Config, Krc4Emulator
from rtctl.sim.world import World

RSI_DOCS = Path(__file__).resolve().parents[3] / "docs" / "rsi"
# file → (RECEIVE element, keys, HOLDON the mode needs)
FILES = {
    "RSI_EthernetConfig.xml": ("cartesian_element", CART, "0"),  # #RELATIVE
    "RSI_EthernetConfig_absolute.xml": ("cartesian_element", CART, "1"),  # #ABSOLUTE
    "RSI_EthernetConfig_joint.xml": ("joint_element", JOINT, "0"),  # #RELATIVE
}


@pytest.mark.parametrize("name", sorted(FILES))
def test_ethernet_config_matches_the_daemon_defaults(name: str) -> None:
    root = ET.parse(RSI_DOCS / name).getroot()
    cfg = RsiConfig()
    assert root.tag == "ROOT"
    assert int(root.findtext("CONFIG/PORT", "")) == RSI_DEFAULT_PORT == cfg.listen_port
    assert root.findtext("CONFIG/SENTYPE") == cfg.sentype
    assert root.findtext("CONFIG/ONLYSEND") == "FALSE"  # the robot waits for our reply
    send = [e.get("TAG") for e in root.iterfind("SEND/ELEMENTS/ELEMENT")]
    assert send == ["DEF_RIst", "DEF_RSol", "DEF_AIPos", "DEF_ASPos", "DEF_Delay"]
    element_key, keys, holdon = FILES[name]
    recv = root.findall("RECEIVE/ELEMENTS/ELEMENT")
    assert [e.get("TAG") for e in recv] == [f"{getattr(cfg, element_key)}.{k}" for k in keys]
    assert [e.get("INDX") for e in recv] == [str(i) for i in range(1, 7)]
    assert {e.get("HOLDON") for e in recv} == {holdon}
    assert {e.get("TYPE") for e in recv} == {"DOUBLE"}


def test_the_emulators_packet_has_the_send_lists_shape_and_takes_the_fast_path() -> None:
    pkt = Krc4Emulator(Krc4Config(), World())._packet(1_000_000)
    tags = re.findall(rb"<(\w+)[ >]", pkt)
    assert tags == [b"Rob", b"RIst", b"RSol", b"AIPos", b"ASPos", b"Delay", b"IPOC"]
    assert parse_fast(pkt) is not None


def test_default_reply_uses_the_receive_lists_names() -> None:
    reply = ReplyBuilder().build(7, (0.0,) * 6).decode()
    assert reply.startswith('<Sen Type="ImFree"><RKorr X="0.00000" Y=')
    assert all(f' {k}="' in reply for k in CART)
