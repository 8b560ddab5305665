"""krl/*.src and *.dat follow KUKA's template and the order sensor-guided motion needs.

A structural check of the statements, not a KRL interpreter: the INI fold with BAS(#INITMOV,0),
$BASE/$TOOL set from named numbers before any motion, every position declared in the .dat, the
RSI calls in their order with each return value checked, and the program's RSI_ON paired with
its ETHERNET config's HOLDON.  The calibration program rtctl_capture (RSI on and off at each of
six poses, for `rtctl calibrate capture`) has the same template and its own order and poses.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rtctl.geometry import rot_zyx_deg
from rtctl.rsi_config import parse_ethernet_config, parse_krl

KRL = Path(__file__).resolve().parents[3] / "krl"
PROGRAMS = ["rtctl_absolute", "rtctl_joint", "rtctl_relative"]  # one per mode, each with its XML
CAPTURE = "rtctl_capture"  # the calibration poses; uses rtctl_relative's context and XML
POSES = [f"XCAL{i}" for i in range(1, 7)]
MOTION = re.compile(r"^(PTP|LIN|CIRC|PTP_REL|LIN_REL)\s+(\w+)", re.IGNORECASE)


def code(path: Path) -> list[tuple[int, str]]:
    """(line number, statement) without comments, fold markers, blank lines or the & header."""
    out = []
    for n, raw in enumerate(path.read_text().splitlines(), start=1):
        stmt = raw.split(";", 1)[0].strip()
        if stmt and not stmt.startswith("&"):  # &ACCESS, &REL, &PARAM: the editor's header
            out.append((n, stmt))
    return out


def first(lines: list[tuple[int, str]], pattern: str) -> int:
    hits = [n for n, s in lines if re.search(pattern, s, re.IGNORECASE)]
    assert hits, f"no statement matches {pattern!r}"
    return hits[0]


def dat_declarations(name: str) -> dict[str, str]:
    """Name → type of every DECL in the .dat."""
    decl = re.compile(r"^DECL\s+(?:GLOBAL\s+)?(\w+)\s+(\w+)\s*=", re.IGNORECASE)
    return {
        m.group(2).upper(): m.group(1).upper() for _n, s in code(KRL / f"{name}.dat") if (m := decl.match(s))
    }


def e6pos(name: str) -> dict[str, dict[str, float]]:
    """Name → {X, Y, Z, A, B, C, ...} of every E6POS aggregate in the .dat."""
    decl = re.compile(r"^DECL\s+(?:GLOBAL\s+)?E6POS\s+(\w+)\s*=\s*\{(.*)\}$", re.IGNORECASE)
    return {
        m.group(1).upper(): {k.upper(): float(v) for k, v in re.findall(r"(\w+)\s+(-?[\d.]+)", m.group(2))}
        for _n, s in code(KRL / f"{name}.dat")
        if (m := decl.match(s))
    }


def assert_every_rsi_return_is_checked(lines: list[tuple[int, str]]) -> set[str]:
    """`ret = RSI_x(...)` then IF (ret <> RSIOK) THEN / HALT / ENDIF at once; the functions called so."""
    calls = [
        (i, n, s) for i, (n, s) in enumerate(lines) if re.match(r"ret\s*=\s*RSI_\w+\s*\(", s, re.IGNORECASE)
    ]
    for i, n, s in calls:
        assert re.fullmatch(r"IF\s*\(\s*ret\s*<>\s*RSIOK\s*\)\s*THEN", lines[i + 1][1], re.IGNORECASE), (n, s)
        assert lines[i + 2][1].upper() == "HALT" and lines[i + 3][1].upper() == "ENDIF", (n, s)
    return {re.match(r"ret\s*=\s*(RSI_\w+)", s, re.IGNORECASE).group(1).upper() for _i, _n, s in calls}  # type: ignore[union-attr]


def test_there_is_a_program_per_mode() -> None:
    # Each mode's program has its ETHERNET config; the capture program is the only other one.
    assert sorted(p.name.removesuffix("_ethernet.xml") for p in KRL.glob("*_ethernet.xml")) == PROGRAMS
    assert sorted(p.stem for p in KRL.glob("*.src")) == sorted([*PROGRAMS, CAPTURE])


@pytest.mark.parametrize("name", [*PROGRAMS, CAPTURE])
def test_the_program_is_kukas_template_around_one_def(name: str) -> None:
    text = (KRL / f"{name}.src").read_text()
    lines = code(KRL / f"{name}.src")
    assert text.startswith("&ACCESS RVP\n")
    assert lines[0][1].upper() == f"DEF {name.upper()}( )" and lines[-1][1].upper() == "END"
    dat = code(KRL / f"{name}.dat")
    assert dat[0][1].upper() == f"DEFDAT {name.upper()}" and dat[-1][1].upper() == "ENDDAT"
    # The INI fold, as KUKA's templates have it: BAS(#INITMOV,0) inside ;FOLD INI ... ;ENDFOLD (INI).
    fold = re.search(r"^;FOLD INI\b.*?^;ENDFOLD \(INI\)", text, re.MULTILINE | re.DOTALL)
    assert fold is not None
    assert re.search(r"^\s*BAS\s*\(\s*#INITMOV\s*,\s*0\s*\)", fold.group(0), re.MULTILINE)
    opened = sum(1 for _n, s in lines if re.match(r"IF\b", s, re.IGNORECASE))
    assert opened == sum(1 for _n, s in lines if s.upper() == "ENDIF")


@pytest.mark.parametrize("name", [*PROGRAMS, CAPTURE])
def test_base_and_tool_come_from_named_numbers_before_any_motion(name: str) -> None:
    lines = code(KRL / f"{name}.src")
    decl = dat_declarations(name)
    base = re.search(r"\$BASE\s*=\s*BASE_DATA\[(\w+)\]", " ".join(s for _n, s in lines), re.IGNORECASE)
    tool = re.search(r"\$TOOL\s*=\s*TOOL_DATA\[(\w+)\]", " ".join(s for _n, s in lines), re.IGNORECASE)
    assert base and tool
    assert decl[base.group(1).upper()] == "INT" and decl[tool.group(1).upper()] == "INT"
    motion = first(lines, MOTION.pattern)
    assert first(lines, r"\$BASE\s*=") < motion and first(lines, r"\$TOOL\s*=") < motion


@pytest.mark.parametrize("name", [*PROGRAMS, CAPTURE])
def test_every_position_moved_to_is_declared_in_the_dat(name: str) -> None:
    decl = dat_declarations(name)
    targets = [
        (m.group(1).upper(), m.group(2).upper())
        for _n, s in code(KRL / f"{name}.src")
        if (m := MOTION.match(s))
    ]
    assert targets
    for kind, target in targets:
        expected = {"FRAME"} if kind.endswith("_REL") else {"E6POS", "E6AXIS", "POS", "AXIS", "FRAME"}
        assert decl.get(target) in expected, (kind, target, decl.get(target))


@pytest.mark.parametrize("name", PROGRAMS)
def test_rsi_create_on_movecorr_off_in_order_each_return_value_checked(name: str) -> None:
    lines = code(KRL / f"{name}.src")
    at = {f: first(lines, rf"\b{f}\s*\(") for f in ("RSI_CREATE", "RSI_ON", "RSI_MOVECORR", "RSI_OFF")}
    assert at["RSI_CREATE"] < at["RSI_ON"] < at["RSI_MOVECORR"] < at["RSI_OFF"]
    # Approach before RSI_ON, with the advance run stopped so that RSI_ON finds the robot there;
    # the retract only after RSI_OFF.
    motions = [n for n, s in lines if MOTION.match(s)]
    assert min(motions) < first(lines, r"^WAIT SEC 0$") < at["RSI_CREATE"]
    assert not [n for n in motions if at["RSI_ON"] < n < at["RSI_OFF"]]
    assert max(motions) > at["RSI_OFF"]
    assert re.search(rf'RSI_CREATE\s*\(\s*"{name}"', dict(lines)[at["RSI_CREATE"]], re.IGNORECASE)
    # Every RSI function's result is tested at once: `ret = RSI_x(...)` then IF (ret <> RSIOK) ... HALT.
    assert assert_every_rsi_return_is_checked(lines) >= {"RSI_CREATE", "RSI_ON", "RSI_OFF"}


@pytest.mark.parametrize("name", PROGRAMS)
def test_the_programs_rsi_on_pairs_with_its_ethernet_configs_holdon(name: str) -> None:
    krl = parse_krl(KRL / f"{name}.src")
    xml = parse_ethernet_config(KRL / f"{name}_ethernet.xml")
    _kind, element = xml.correction()
    holdon = {e.holdon for e in xml.receive_group(element).values()}
    assert holdon == ({0} if krl.mode == "relative" else {1})
    assert krl.context == name


def test_capture_stands_at_each_pose_with_rsi_on_and_moves_only_with_it_off() -> None:
    lines = code(KRL / f"{CAPTURE}.src")
    motions = [(n, m.group(2).upper()) for n, s in lines if (m := MOTION.match(s))]
    assert [t for _n, t in motions] == ["XHOME", *POSES, "XHOME"]

    def at(pattern: str) -> list[int]:
        return [n for n, s in lines if re.search(pattern, s, re.IGNORECASE)]

    wait, on = at(r"^WAIT SEC 0$"), at(r"\bRSI_ON\s*\(")
    corr, off = at(r"\bRSI_MOVECORR\s*\("), at(r"\bRSI_OFF\s*\(")
    # One of each per pose, between the move onto it and the move away: RSI_ON finds the robot
    # standing there (WAIT SEC 0 stops the advance run), and no motion runs while RSI is on.
    assert len(wait) == len(on) == len(corr) == len(off) == len(POSES)
    for i, pose in enumerate(POSES):
        here, leave = motions[i + 1][0], motions[i + 2][0]
        assert motions[i + 1][1] == pose
        assert here < wait[i] < on[i] < corr[i] < off[i] < leave, (pose, wait[i], on[i], corr[i], off[i])
    create, delete = at(r"\bRSI_CREATE\s*\("), at(r"\bRSI_DELETE\s*\(")
    assert len(create) == len(delete) == 1
    assert create[0] < on[0] and delete[0] > off[-1]
    assert re.search(r'RSI_CREATE\s*\(\s*"rtctl_relative"', dict(lines)[create[0]], re.IGNORECASE)
    assert assert_every_rsi_return_is_checked(lines) == {"RSI_CREATE", "RSI_ON", "RSI_OFF", "RSI_DELETE"}


def test_capture_reads_as_the_default_mode_and_pairs_with_its_ethernet_config() -> None:
    krl = parse_krl(KRL / f"{CAPTURE}.src")
    assert (krl.mode, krl.cycle_ms, krl.context) == ("relative", 4, "rtctl_relative")
    xml = parse_ethernet_config(KRL / f"{krl.context}_ethernet.xml")
    _kind, element = xml.correction()
    assert {e.holdon for e in xml.receive_group(element).values()} == {0}
    assert xml.find("Stop") is not None  # how capture moves the program on to the next pose


def test_capture_poses_spread_in_position_and_turn_about_more_than_one_axis() -> None:
    pos = e6pos(CAPTURE)
    assert set(POSES) <= set(pos)
    xyz = np.array([[pos[p][k] for k in "XYZ"] for p in POSES])
    # RMS distance from the best-fit line through the centroid, as the fit measures it against
    # its --min-spread-mm (10 mm): the points neither coincide nor lie on one line.
    spread_mm = np.linalg.svd(xyz - xyz.mean(axis=0), compute_uv=False) / np.sqrt(len(POSES))
    assert spread_mm[1] > 10.0, spread_mm
    # The relative rotations the pose-mode fit uses (each pose against the first, then each against
    # the next; rtctl.calibration.fit_base_tracker_and_tool_probe), as rotation vectors: their RMS
    # spread along the second principal direction is the turn about a second axis, which the fit
    # wants at 5 deg or more, or the probe offset is not determined.
    R = [rot_zyx_deg(pos[p]["A"], pos[p]["B"], pos[p]["C"]) for p in POSES]
    pairs = [(0, j) for j in range(1, len(R))] + [(i, i + 1) for i in range(1, len(R) - 1)]
    rotvec_deg = np.degrees([Rotation.from_matrix(R[i].T @ R[j]).as_rotvec() for i, j in pairs])
    turn_deg = np.linalg.svd(rotvec_deg, compute_uv=False) / np.sqrt(len(pairs))
    assert turn_deg[1] > 5.0, turn_deg
