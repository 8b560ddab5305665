"""Sensor-guided motion end to end: daemon, KRC4 emulator and tracker as processes on loopback."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np
import pytest

from rtctl.examples import TIP_Z_MM, thesis_cut_path
from rtctl.recording import load_recording
from rtctl.summary import summarize
from rtctl.testing.plugin import shared_machine_cell, shared_machine_config

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "thesis-cut.path"
NOMINAL_Y_MM = float(thesis_cut_path().points_mm_deg[0, 1])
CUT_X_MM = (1482.0, 1568.0)  # inside the pass, away from its ends


def cut_deviation(truth: dict[str, list[list[float]]]) -> np.ndarray:
    """True tool (y, z) off the nominal straight line, for cycles inside the pass."""
    tool = np.array(truth["true_tool"])
    cmd = np.array(truth["commanded"])
    inside = (cmd[:, 0] > CUT_X_MM[0]) & (cmd[:, 0] < CUT_X_MM[1]) & (tool[:, 0] > CUT_X_MM[0])
    return tool[inside][:, 1:3] - np.array([NOMINAL_Y_MM, TIP_Z_MM])


def run_path(rtctl_cell, rtctl_daemon, *daemon_args: str) -> tuple[dict, dict, dict, dict]:  # type: ignore[no-untyped-def]
    cell = rtctl_cell(*shared_machine_cell())
    daemon = rtctl_daemon(cell, "--path", str(EXAMPLE), *daemon_args, config=shared_machine_config())
    daemon.wait_state("running", timeout_s=30)
    st = daemon.wait_state("done", timeout_s=240)
    cell.request("rsi_off")
    robot = cell.request("stats")
    truth = cell.request("truth")
    err = cell.request("pose")["kinematic_error"]
    daemon.stop()
    rec = summarize(load_recording(daemon.recording()))
    return st, robot, truth, {"recording": rec, "kinematic_error": err}


def test_example_path_at_programmed_feed_follows_within_0p1mm_despite_robot_error(
    rtctl_cell,
    rtctl_daemon,  # type: ignore[no-untyped-def]
) -> None:
    st, robot, truth, extra = run_path(rtctl_cell, rtctl_daemon)
    assert np.linalg.norm(extra["kinematic_error"][:3]) > 0.9  # the cell injects ~1 mm of robot error
    dev = cut_deviation(truth)
    assert len(dev) > 10_000  # ~86 mm at 82 mm/min ≈ 63 s of cycles
    rms_true = float(np.sqrt(np.mean(np.sum(dev**2, axis=1))))
    rms_tracked = extra["recording"]["error_cut_mm"]["rms"]
    print(f"true path error RMS {rms_true:.4f} mm, tracker-seen RMS {rms_tracked:.4f} mm")
    assert rms_true <= 0.1
    assert rms_tracked <= 0.1
    # The robot never stopped for missed replies, and the daemon reports the robot's late count.
    assert robot["rsi_timeouts"] == 0 and not robot["rsi_stopped"]
    assert st["robot_late_count"] <= robot["late_replies"]
    print(f"late replies as the robot counted them: {robot['late_replies']} of {robot['cycles']}")


def test_losing_the_tracker_mid_path_holds_the_robot_still(rtctl_cell, rtctl_daemon) -> None:  # type: ignore[no-untyped-def]
    cell = rtctl_cell(*shared_machine_cell())
    # The tracker is lost for 2 s, far past any staleness limit: the machine's (shared_machine_config,
    # 100 ms) keeps a VM stall after the resume from holding the cut a second time (seen in CI).
    daemon = rtctl_daemon(cell, "--path", str(EXAMPLE), "--feed-scale", "5", config=shared_machine_config())
    daemon.wait_state("running", "cut", timeout_s=60)
    time.sleep(0.5)
    assert cell.tracker("dropout 2.0").startswith("ok")
    t0 = time.monotonic()
    st = daemon.wait_state("hold", timeout_s=5)
    assert time.monotonic() - t0 < 1.0
    assert any("stale" in a["message"] or "tracker" in a["message"] for a in st["alarms"])
    time.sleep(0.1)  # the servo settles on the held command
    a = np.array(cell.request("pose")["commanded"])
    time.sleep(0.5)
    b = np.array(cell.request("pose")["commanded"])
    assert np.array_equal(a, b)  # not a micrometre of motion while held
    time.sleep(2.0)  # tracker back
    resumed = daemon.api("resume")
    assert resumed["ok"], resumed
    daemon.wait_state("done", timeout_s=120)
    cell.request("rsi_off")
    daemon.stop()
    cols = load_recording(daemon.recording())
    held = cols["state"] == "hold"
    assert held.sum() > 100
    corr = np.stack([cols[f"corr_{k}"] for k in "xyzabc"], axis=1)
    assert np.all(corr[held] == 0.0)
    assert cell.request("stats")["rsi_timeouts"] == 0


def test_bad_packets_never_crash_the_daemon_or_move_the_robot(rtctl_cell, rtctl_daemon) -> None:  # type: ignore[no-untyped-def]
    cell = rtctl_cell(*shared_machine_cell())
    daemon = rtctl_daemon(cell, "--path", str(EXAMPLE), "--feed-scale", "5", config=shared_machine_config())
    daemon.wait_state("running", "cut", timeout_s=60)
    foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    foreign.bind(("127.0.0.2", 0))
    local = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    local.bind(("127.0.0.1", 0))
    local.settimeout(0.5)
    good_shape = b'<Rob TYPE="KUKA"><RIst X="0" Y="0" Z="0" A="0" B="0" C="0"/><IPOC>1</IPOC></Rob>'
    with_ipoc = {  # readable IPOC: answered once, with "stay still" and that IPOC
        5: b"<Rob TYPE='KUKA'><IPOC>5</IPOC>",  # truncated XML
        7: b'<Rob TYPE="KUKA"><RIst X="nan" Y="0" Z="0" A="0" B="0" C="0"/><IPOC>7</IPOC></Rob>',
    }
    without_ipoc = [  # nothing to answer to: counted, never answered
        b"<Rob TYPE='KUKA'><IPOC>5",
        b'<Rob TYPE="KUKA"><IPOC>x</IPOC></Rob>',
        b"\x00\xff" * 100,
        b"<Rob>" + b"A" * 5000 + b"</Rob>",
    ]
    for _ in range(20):
        foreign.sendto(good_shape, ("127.0.0.1", cell.rsi_port))
    for ipoc, data in with_ipoc.items():
        local.sendto(data, ("127.0.0.1", cell.rsi_port))
        r = local.recv(4096)
        assert b'X="0.00000" Y="0.00000" Z="0.00000"' in r  # relative mode: a zero increment
        assert f"<IPOC>{ipoc}</IPOC>".encode() in r
    local.settimeout(0.3)
    for data in without_ipoc:
        local.sendto(data, ("127.0.0.1", cell.rsi_port))
        with pytest.raises(TimeoutError):
            local.recv(4096)
    st = daemon.status()
    assert st["link"]["foreign"] == 20
    assert st["link"]["malformed"] == len(with_ipoc) + len(without_ipoc)
    assert st["link"]["no_ipoc"] == len(without_ipoc)
    assert st["state"] == "running"
    daemon.wait_state("done", timeout_s=120)
    cell.request("rsi_off")
    assert cell.request("stats")["rsi_timeouts"] == 0


@pytest.mark.parametrize(
    ("cell_args", "config"),
    [
        (("--mode", "absolute", "--holdon", "1"), {"rsi": {"mode": "absolute"}}),
        # limits.step_mm is per cycle: at 12 ms the 4 ms cell's 0.1 mm (25 mm/s) is 0.3 mm.
        (("--cycle-ms", "12"), {"rsi": {"cycle_ms": 12}, "limits": {"step_mm": 0.3}}),
    ],
    ids=["absolute-holdon1", "ipo-12ms"],
)
def test_absolute_mode_and_the_12ms_cycle_follow_the_path(
    rtctl_cell, rtctl_daemon, cell_args, config
) -> None:  # type: ignore[no-untyped-def]
    cell = rtctl_cell(*shared_machine_cell(*cell_args))
    daemon = rtctl_daemon(
        cell, "--path", str(EXAMPLE), "--feed-scale", "5", config=shared_machine_config(config)
    )
    daemon.wait_state("done", timeout_s=180)
    cell.request("rsi_off")
    robot = cell.request("stats")
    dev = cut_deviation(cell.request("truth"))
    rms = float(np.sqrt(np.mean(np.sum(dev**2, axis=1))))
    print(f"{cell_args}: true path error RMS {rms:.4f} mm over {len(dev)} cycles")
    assert len(dev) > 300 and rms <= 0.1
    assert robot["rsi_timeouts"] == 0
