"""The robot's RSI files against rtctl's [rsi]: what `rtctl rsi check-config` says, and its errors."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from rtctl import cli
from rtctl.errors import InputError
from rtctl.rsi_check import check
from rtctl.rsi_config import parse_ethernet_config, parse_krl
from rtctl.runtime.config import load_config

REPO = Path(__file__).resolve().parents[3]
KRL = REPO / "krl"
EXAMPLE = REPO / "systemd" / "rtctl.toml.example"
# The kit's modes: (mode, correction) of rtctl's [rsi] each pair of files is for.
KITS = {
    "rtctl_relative": ("relative", "cartesian"),
    "rtctl_absolute": ("absolute", "cartesian"),
    "rtctl_joint": ("relative", "joint"),
}


def rsi_for(kit: str):  # the example cell config, set to the kit's mode
    mode, correction = KITS[kit]
    return replace(load_config(EXAMPLE).rsi, mode=mode, correction=correction)


def test_the_kit_ships_one_program_and_one_ethernet_config_per_mode() -> None:
    assert sorted(p.name for p in KRL.glob("*_ethernet.xml")) == sorted(f"{k}_ethernet.xml" for k in KITS)
    for kit in KITS:
        assert (KRL / f"{kit}.src").is_file() and (KRL / f"{kit}.dat").is_file()


@pytest.mark.parametrize("kit", sorted(KITS))
def test_every_shipped_config_agrees_with_the_example_cell_config_set_to_its_mode(kit: str) -> None:
    xml = parse_ethernet_config(KRL / f"{kit}_ethernet.xml")
    krl = parse_krl(KRL / f"{kit}.src")
    bad, notes = check(xml, rsi_for(kit), krl)
    assert bad == []
    assert notes == []  # the fast parser's SEND list, and nothing in RECEIVE that rtctl does not send
    assert xml.find("Stop") is not None and krl.cycle_ms == 4


def test_the_example_config_is_the_default_kit_and_the_cli_says_ok(
    capsys: pytest.CaptureFixture[str],
) -> None:
    xml = KRL / "rtctl_relative_ethernet.xml"
    assert cli.main(["rsi", "check-config", str(xml), "--config", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("OK: ") and "192.168.1.20:49152" in out[0]


def test_a_mode_the_config_does_not_have_is_named_on_both_sides(capsys: pytest.CaptureFixture[str]) -> None:
    # The absolute kit against the relative example: its HOLDON and its RSI_ON are both wrong for it.
    assert (
        cli.main(["rsi", "check-config", str(KRL / "rtctl_absolute_ethernet.xml"), "--config", str(EXAMPLE)])
        == 1
    )
    out = capsys.readouterr().out
    mismatches = [line for line in out.splitlines() if line.startswith("mismatch: ")]
    assert len(mismatches) == 2
    assert "HOLDON = 1" in mismatches[0] and "rsi.mode = relative needs HOLDON = 0" in mismatches[0]
    assert "RSI_ON(#ABSOLUTE)" in mismatches[1] and "rsi.mode = relative" in mismatches[1]


def edited(tmp_path: Path, old: str, new: str, kit: str = "rtctl_relative") -> Path:
    text = (KRL / f"{kit}_ethernet.xml").read_text()
    assert old in text
    out = tmp_path / f"{kit}_ethernet.xml"
    out.write_text(text.replace(old, new))
    return out


def mismatches(xml_file: Path, kit: str = "rtctl_relative", cycle_ms: int = 4) -> list[str]:
    bad, _notes = check(parse_ethernet_config(xml_file), replace(rsi_for(kit), cycle_ms=cycle_ms), None)
    return bad


@pytest.mark.parametrize(
    ("old", "new", "named"),
    [
        (
            "<PORT>49152</PORT>",
            "<PORT>49153</PORT>",
            "port: robot XML CONFIG/PORT = 49153, rtctl rsi.listen_port = 49152",
        ),
        (
            "<IP_NUMBER>192.168.1.20</IP_NUMBER>",
            "<IP_NUMBER>192.168.1.21</IP_NUMBER>",
            "IP: robot XML CONFIG/IP_NUMBER = 192.168.1.21 (where the robot sends), "
            "rtctl rsi.listen_host = 192.168.1.20",
        ),
        (
            '<ELEMENT TAG="RKorr.Z" TYPE="DOUBLE" INDX="3" HOLDON="0" />',
            "",
            "robot XML RECEIVE lacks RKorr.Z",
        ),
        (
            '<ELEMENT TAG="Stop" TYPE="BOOL" INDX="7" HOLDON="0" />',
            "",
            "Stop: robot XML RECEIVE has no Stop element",
        ),
        ('<ELEMENT TAG="DEF_Delay" TYPE="LONG" INDX="INTERNAL" />', "", "SEND: robot XML has no DEF_Delay"),
        (
            "<SENTYPE>ImFree</SENTYPE>",
            "<SENTYPE>Other</SENTYPE>",
            "SENTYPE: robot XML CONFIG/SENTYPE = Other",
        ),
        (
            "<ONLYSEND>FALSE</ONLYSEND>",
            "<ONLYSEND>TRUE</ONLYSEND>",
            "ONLYSEND: robot XML CONFIG/ONLYSEND = TRUE",
        ),
        (
            'TAG="RKorr.B" TYPE="DOUBLE" INDX="5" HOLDON="0"',
            'TAG="RKorr.B" TYPE="DOUBLE" INDX="5" HOLDON="1"',
            "RKorr.B",
        ),
    ],
    ids=["port", "ip", "missing-tag", "missing-stop", "missing-delay", "sentype", "onlysend", "holdon"],
)
def test_each_disagreement_is_one_mismatch_naming_both_sides(
    tmp_path: Path, old: str, new: str, named: str
) -> None:
    bad = mismatches(edited(tmp_path, old, new))
    assert len(bad) == 1, bad
    assert named in bad[0]


def test_a_robot_xml_with_the_wrong_port_is_one_line_and_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    xml = edited(tmp_path, "<PORT>49152</PORT>", "<PORT>49153</PORT>")
    assert (
        cli.main(
            [
                "rsi",
                "check-config",
                str(xml),
                "--config",
                str(EXAMPLE),
                "--krl",
                str(KRL / "rtctl_relative.src"),
            ]
        )
        == 1
    )
    out = capsys.readouterr()
    assert out.out == "mismatch: port: robot XML CONFIG/PORT = 49153, rtctl rsi.listen_port = 49152\n"
    assert out.err.strip().endswith("1 mismatch(es)")


def test_the_cycle_comes_from_the_programs_rsi_on(tmp_path: Path) -> None:
    src = tmp_path / "rtctl_relative.src"
    src.write_text((KRL / "rtctl_relative.src").read_text().replace("#IPO_FAST)", "#IPO)"))
    krl = parse_krl(src)
    assert krl.cycle_ms == 12
    bad, _ = check(parse_ethernet_config(KRL / "rtctl_relative_ethernet.xml"), rsi_for("rtctl_relative"), krl)
    assert len(bad) == 1 and "cycle: KRL" in bad[0] and "= 12 ms, rtctl rsi.cycle_ms = 4" in bad[0]


def test_the_daemon_must_send_stop_when_the_robot_reads_it() -> None:
    rsi = replace(rsi_for("rtctl_relative"), with_stop=False)
    bad, _ = check(parse_ethernet_config(KRL / "rtctl_relative_ethernet.xml"), rsi, None)
    assert len(bad) == 1 and "rsi.with_stop = false" in bad[0]


def test_without_a_config_the_defaults_are_checked_and_the_loopback_address_is_a_mismatch(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert cli.main(["rsi", "check-config", str(KRL / "rtctl_relative_ethernet.xml")]) == 1
    out = capsys.readouterr()
    assert "rtctl rsi.listen_host = 127.0.0.1" in out.out and "built-in defaults" in out.err


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("</CONFIG>", "</CONFG>", ":16: column 6: not well-formed XML: mismatched tag"),
        ("<PORT>49152</PORT>", "", ":6: <CONFIG> lacks <PORT>"),
        (
            "<PORT>49152</PORT>",
            "<PORT>70000</PORT>",
            ":11: <PORT>: must be a UDP port 1..65535 (got '70000')",
        ),
        (
            'TAG="RKorr.Y" TYPE="DOUBLE" INDX="2"',
            'TAG="RKorr.Y" TYPE="DOUBLE"',
            ":37: <ELEMENT> in RECEIVE lacks attribute INDX",
        ),
        (
            'INDX="7" HOLDON="0"',
            'INDX="6" HOLDON="0"',
            ':42: <ELEMENT TAG="Stop"> in RECEIVE: INDX 6 is already RKorr.C\'s',
        ),
        ('TYPE="BOOL"', 'TYPE="BIT"', ':42: <ELEMENT TAG="Stop"> in RECEIVE: TYPE must be one of BOOL'),
    ],
    ids=["malformed", "missing-element", "bad-port", "missing-attribute", "shared-channel", "bad-type"],
)
def test_a_broken_file_is_one_line_naming_file_line_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str, message: str
) -> None:
    xml = edited(tmp_path, old, new)
    with pytest.raises(InputError) as exc:
        parse_ethernet_config(xml)
    assert str(exc.value).startswith(str(xml) + message), str(exc.value)
    assert cli.main(["rsi", "check-config", str(xml)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"rtctl: error: {exc.value}" and "\n" not in err


def test_a_program_without_an_rsi_on_is_refused(tmp_path: Path) -> None:
    src = tmp_path / "x.src"
    src.write_text("DEF x( )\n; ret = RSI_ON(#RELATIVE) only in a comment\nEND\n")
    with pytest.raises(InputError, match=r"x.src: expected an RSI_ON.*found 0"):
        parse_krl(src)


@pytest.mark.parametrize(
    ("second", "says"),
    [("RSI_ON(#ABSOLUTE, #IPO_FAST)", "absolute, 4 ms"), ("RSI_ON(#RELATIVE, #IPO)", "relative, 12 ms")],
    ids=["mode", "cycle"],
)
def test_several_rsi_on_must_agree_and_the_one_that_does_not_is_named(
    tmp_path: Path, second: str, says: str
) -> None:
    src = tmp_path / "x.src"
    # The second call leaves the cycle out: #IPO_FAST, the same as the first one's.
    head = "DEF x( )\nret = RSI_ON(#RELATIVE, #IPO_FAST)\nret = RSI_ON(#RELATIVE)\n"
    src.write_text(f"{head}ret = {second}\nEND\n")
    with pytest.raises(InputError) as exc:
        parse_krl(src)
    assert str(exc.value) == (
        f"{src}:4: RSI_ON says {says}, but the one on line 2 says relative, 4 ms: "
        "the daemon runs one mode and one cycle"
    )
    src.write_text(f"{head}END\n")
    krl = parse_krl(src)
    assert (krl.mode, krl.cycle_ms, krl.line) == ("relative", 4, 2)
