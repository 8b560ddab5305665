"""The robot-side kit end to end: the KRC4 emulator process configured from each shipped ETHERNET
config (``rtctl sim krc4 --rsi-config krl/X_ethernet.xml``) talks to a minimal sensor on loopback
that answers as the daemon's reply builder does, and ends its robot program when told Stop = 1."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest

from rtctl.drivers.rsi_protocol import CART, JOINT, ReplyBuilder, parse_fast, parse_robot
from rtctl.rsi_config import parse_ethernet_config

pytestmark = pytest.mark.hil

KRL = Path(__file__).resolve().parents[2] / "krl"
STOP_AT = 100  # the sensor says Stop = 1 from this packet on


@pytest.mark.parametrize("kit", ["rtctl_relative", "rtctl_absolute", "rtctl_joint"])
def test_the_emulator_runs_each_kits_config_and_ends_the_program_on_stop(rtctl_cell, kit: str) -> None:  # type: ignore[no-untyped-def]
    xml_file = KRL / f"{kit}_ethernet.xml"
    xml = parse_ethernet_config(xml_file)
    kind, element = xml.correction()
    world = ["--world", "simple"] if kind == "cartesian" else []  # joint corrections need the model
    # A shared test machine stalls now and then: a long Timeout, and no restart after an RSI stop.
    cell = rtctl_cell(
        "--rsi-config", str(xml_file), "--timeout-cycles", "1000", "--rsi-retry-s", "-1", *world,
        tracker=False, max_seconds=30.0,
    )  # fmt: skip
    builder = ReplyBuilder(xml.sentype, element, CART if kind == "cartesian" else JOINT, with_stop=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    received = fast = after_stop = 0
    try:
        sock.bind(("127.0.0.1", cell.rsi_port))  # the emulator sends to --daemon-port, not the XML's
        sock.settimeout(0.5)
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            try:
                data, addr = sock.recvfrom(4096)
            except TimeoutError:
                break  # the robot stopped sending
            pkt = parse_robot(data)
            received += 1
            fast += parse_fast(data) is not None
            after_stop += received > STOP_AT
            sock.sendto(builder.build(pkt.ipoc, (0.0,) * 6, stop=received >= STOP_AT), addr)
    finally:
        sock.close()
    st = cell.request("stats")
    # The first Stop reply the robot takes in time ends the session: one more packet per late reply.
    assert received >= STOP_AT and after_stop <= 1 + st["late_replies"]
    assert fast == received  # the shipped SEND list is the daemon's fast path, packet after packet
    assert st["program_state"] == "done" and st["movecorr_stops"] == 1 and st["rsi_off"]
    assert st["replies"] + st["late_replies"] >= STOP_AT - 1  # every packet answered, in time or late
    assert st["replies"] > STOP_AT // 2 and st["wrong_sentype"] == 0 and st["unparsable"] == 0
    assert 0 <= st["cycles"] - received <= st["unanswered_before_connect"]  # sent before the bind, lost
    assert not st["running"]  # the robot program ended; the cell still answers its control port
