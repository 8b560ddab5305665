"""docs/commissioning.md walked in order against the emulators, with the kit's own files.

The cell's tracker stands away from the robot (``--tracker-frame``, a frame only the twin knows),
so the identity frames are wrong, as on a real cell before calibration.  The robot is the KRC4
emulator configured from the kit's ETHERNET config (krl/rtctl_relative_ethernet.xml); each robot
program (the cut's rtctl_relative, the capture program rtctl_capture) is one cell process, as an
operator selects one program after the other on the smartPAD.  In order:

1. ``rtctl rsi check-config`` the kit against the cell config (systemd/rtctl.toml.example);
2. the first dry run: no feedback, the path streamed, ``Stop`` at its end ends the robot program;
3. arming with feedback refused while the frames are the uncalibrated defaults;
4. ``rtctl calibrate capture`` at each pose of krl/rtctl_capture.dat, the program moving on at each;
5. ``rtctl calibrate --pairs`` writes [frames], which must be the tracker's true frame;
6. with those frames arm and start are accepted, the cut follows the path, and Stop ends the program.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtctl.examples import TIP_Z_MM, thesis_cut_path
from rtctl.geometry import invert, matrix_to_pose, pose_to_matrix
from rtctl.rsi_config import parse_ethernet_config
from rtctl.testing.plugin import shared_machine_cell, shared_machine_config

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]
KRL = REPO / "krl"
XML = KRL / "rtctl_relative_ethernet.xml"
EXAMPLE = str(REPO / "examples" / "thesis-cut.path")
# Where the tracker stands in the robot's base frame (mm, deg): 3 m out, turned to face the robot.
TRACKER_FRAME = (3200.0, 1500.0, -400.0, -150.0, 0.0, 0.0)


def rtctl(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtctl.cli", *args], capture_output=True, text=True, timeout=60, check=False
    )


def capture_poses() -> list[str]:
    """XCAL1..n of the kit's capture program, as the emulator's X,Y,Z,A,B,C."""
    text = (KRL / "rtctl_capture.dat").read_text()
    found = re.findall(
        r"DECL E6POS XCAL(\d+)=\{X ([-\d.]+),Y ([-\d.]+),Z ([-\d.]+),A ([-\d.]+),B ([-\d.]+),C ([-\d.]+)",
        text,
    )
    assert len(found) >= 6, found
    return [",".join(p[1:]) for p in sorted(found, key=lambda p: int(p[0]))]


def kit_cell(rtctl_cell: Any, *extra: str) -> Any:
    return rtctl_cell(
        *shared_machine_cell("--rsi-config", str(XML), "--world", "simple", "--tracker-frame"),
        *(str(v) for v in TRACKER_FRAME),
        *extra,
        max_seconds=240.0,
    )


def program_ended(cell: Any, timeout_s: float = 10.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while (st := cell.request("stats"))["program_state"] != "done" and time.monotonic() < deadline:
        time.sleep(0.1)
    return st


def test_the_commissioning_page_in_order(rtctl_cell, rtctl_daemon, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    xml = parse_ethernet_config(XML)
    rsi = {"with_stop": True, "sentype": xml.sentype}

    # 1. The kit and the cell config agree.
    cell_config = tmp_path / "rtctl.toml"
    shutil.copy(REPO / "systemd" / "rtctl.toml.example", cell_config)
    checked = rtctl("rsi", "check-config", str(XML), "--config", str(cell_config))
    assert checked.returncode == 0 and checked.stdout.startswith("OK: "), checked

    # 2. The first dry run: open loop, and Stop at the end ends the robot program.
    cell = kit_cell(rtctl_cell)
    dry = rtctl_daemon(
        cell, "--path", EXAMPLE, "--dry-run", "--feed-scale", "5",
        config={"rsi": rsi, "frames": {"calibrated_by": ""}},
    )  # fmt: skip
    dry.wait_state("done", timeout_s=200)
    st = program_ended(cell)
    dry.stop()
    assert st["program_state"] == "done" and st["movecorr_stops"] == 1 and st["rsi_off"]
    assert st["rsi_timeouts"] == 0  # it ended on Stop, not on silence
    cell.stop()

    # 3 and 4. The capture program; first, arming with feedback is refused on identity frames.
    poses = capture_poses()
    cell = kit_cell(rtctl_cell, "--capture-poses", *poses)
    daemon = rtctl_daemon(cell, config=shared_machine_config({"rsi": rsi, "frames": {"calibrated_by": ""}}))
    daemon.wait_connected()
    assert daemon.api("load", path=EXAMPLE)["ok"]
    refused = daemon.api("arm")
    assert not refused["ok"] and refused["code"] == "frames", refused
    assert "uncalibrated defaults" in refused["error"] and daemon.status()["state"] == "idle"
    pairs = tmp_path / "pairs.csv"
    for k in range(len(poses)):
        deadline = time.monotonic() + 20.0
        while (
            out := rtctl("calibrate", "capture", "--out", str(pairs), "--socket", str(daemon.socket))
        ).returncode:
            # Refused while the robot is between poses (PTP, RSI off) or still settling.
            assert time.monotonic() < deadline, out.stderr
            time.sleep(0.2)
        assert f"row {k + 1}:" in out.stdout, out.stdout
    st = program_ended(cell)
    assert st["program_state"] == "done" and st["movecorr_stops"] == len(poses) and st["rsi_timeouts"] == 0
    daemon.stop()
    cell.stop()

    # 5. The fit writes [frames]; it must find where the tracker really stands.
    fitted = rtctl("calibrate", "--pairs", str(pairs), "--config", str(cell_config))
    assert fitted.returncode == 0, fitted
    frames = tomllib.loads(cell_config.read_text())["frames"]
    assert frames["calibrated_by"].startswith("rtctl calibrate")
    T_fit = pose_to_matrix(frames["T_base_tracker"])
    err = matrix_to_pose(invert(pose_to_matrix(TRACKER_FRAME)) @ T_fit)
    # The robot's own ~1 mm kinematic error (the twin's) is all the fit may get wrong.
    assert np.linalg.norm(err[:3]) < 2.0 and np.max(np.abs(err[3:])) < 0.2, err
    checked = rtctl("rsi", "check-config", str(XML), "--config", str(cell_config))
    assert checked.returncode == 0, checked  # the written config still loads and agrees

    # 6. With the calibrated frames arm and start are accepted; the cut ends the program with Stop.
    cell = kit_cell(rtctl_cell)
    daemon = rtctl_daemon(
        cell, "--feed-scale", "5", config=shared_machine_config({"rsi": rsi, "frames": frames})
    )
    daemon.wait_connected()
    assert daemon.api("load", path=EXAMPLE)["ok"] and daemon.api("arm")["ok"]
    deadline = time.monotonic() + 30.0
    while not (started := daemon.api("start"))["ok"]:
        assert time.monotonic() < deadline and "frames" not in started["error"], started
        time.sleep(0.2)
    daemon.wait_state("done", timeout_s=200)
    st = program_ended(cell)
    truth = cell.request("truth")
    daemon.stop()
    assert st["program_state"] == "done" and st["movecorr_stops"] == 1 and st["rsi_timeouts"] == 0
    # The true tool (the twin's) on the nominal line through the cut, as test_tracking checks it.
    tool, cmd = np.array(truth["true_tool"]), np.array(truth["commanded"])
    inside = (cmd[:, 0] > 1482) & (cmd[:, 0] < 1568) & (tool[:, 0] > 1482)
    nominal_yz = np.array([float(thesis_cut_path().points_mm_deg[0, 1]), TIP_Z_MM])
    d_mm = np.linalg.norm(tool[inside][:, 1:3] - nominal_yz, axis=1)
    rms_mm = float(np.sqrt(np.mean(d_mm**2)))
    # The loop puts the tool where the calibrated tracker says the path is; what the fit got wrong
    # (the robot's own error at the capture poses, taken for the tracker's frame) it cannot see.
    # So the true error must be the fit's error at the cut, and nothing more: a frame applied
    # inverted, or a raw sample taken through the frames, would show here as millimetres.
    # Where the tool truly is when the daemon believes it on the path's middle pose P: the loop
    # holds T_fit · probe · inv(T_tool_probe fit) on P; the true tool is T_true · probe.
    P = pose_to_matrix([1525.0, *nominal_yz, *thesis_cut_path().points_mm_deg[0, 3:6]])
    T_tp = pose_to_matrix(frames["T_tool_probe"])
    true = pose_to_matrix(TRACKER_FRAME) @ invert(T_fit) @ P @ T_tp
    expected_mm = float(np.linalg.norm(true[1:3, 3] - P[1:3, 3]))
    print(
        f"commissioned cut: true path error RMS {rms_mm:.4f} mm over {len(d_mm)} cycles; "
        f"the fitted frame's own error there {expected_mm:.4f} mm"
    )
    assert len(d_mm) > 1000 and abs(rms_mm - expected_mm) <= 0.1


def test_a_daemon_started_on_a_path_with_uncalibrated_frames_stays_up_idle_and_says_why(  # type: ignore[no-untyped-def]
    rtctl_cell, rtctl_daemon
) -> None:
    cell = rtctl_cell(tracker=False)
    daemon = rtctl_daemon(cell, "--path", EXAMPLE, config={"frames": {"calibrated_by": ""}})
    st = daemon.wait_connected()
    assert st["state"] == "idle" and st["path"] == EXAMPLE  # loaded, not armed
    alarm = next(a for a in st["alarms"] if a["code"] == "arm_refused")
    assert "uncalibrated defaults" in alarm["message"]
    assert cell.request("stats")["replies"] > 0  # and the robot is answered meanwhile
