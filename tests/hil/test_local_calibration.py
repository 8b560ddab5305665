"""Cutting without the tracker: a local calibration through the daemon, then the path open loop.

docs/local-calibration.md walked against the emulators: ``rtctl calibrate local plan`` writes the
poses and their robot program; the KRC4 emulator (its model world: the twin's robot with its own
kinematic error, sim/robot_error.py) runs that program from the written .dat; ``rtctl calibrate
local capture`` takes one pair per pose from the daemon; ``fit`` and ``apply`` make the path; the
daemon streams it with the tracker out of the loop (``--dry-run``).  The truth is the twin's true
tool, which neither the daemon nor the fit sees.

The air cut measures the robot's kinematic error only: no cutting force deflects the arm here.
The cut under load, with the arm's identified stiffness, is tests/hil/test_twin.py's.
"""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rtctl.pathio.krllocal import read_local_poses
from rtctl.recording import load_recording
from rtctl.rsi_config import parse_ethernet_config
from rtctl.testing.plugin import shared_machine_cell, shared_machine_config
from tests.hil.test_sgm import cut_deviation

pytestmark = pytest.mark.hil

REPO = Path(__file__).resolve().parents[2]
XML = REPO / "krl" / "rtctl_relative_ethernet.xml"
EXAMPLE = str(REPO / "examples" / "thesis-cut.path")
POSES = 24  # the budget is 50; 24 keep the test short and still hold the goal


def rtctl(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "rtctl.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )


def rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


@dataclass
class OpenLoop:
    deviation_mm: np.ndarray  # the twin's true tool (y, z) off the nominal line, in the pass
    said: str  # the status's tracker.open_loop
    loop: set[str]  # the recording's loop column over the cut
    injected_yz_mm: np.ndarray  # the twin's kinematic error at the end pose


def open_loop_cut(rtctl_cell: Any, rtctl_daemon: Any, path: str) -> OpenLoop:
    cell = rtctl_cell(*shared_machine_cell())
    daemon = rtctl_daemon(
        cell, "--path", path, "--dry-run", "--feed-scale", "5", config=shared_machine_config()
    )
    said = daemon.wait_state("running", timeout_s=60)["tracker"]["open_loop"]
    daemon.wait_state("done", timeout_s=200)
    cell.request("rsi_off")
    truth = cell.request("truth")
    injected = np.array(cell.request("pose")["kinematic_error"][1:3])
    daemon.stop()
    cell.stop()
    rec = load_recording(daemon.recording())
    loop = set(rec["loop"][rec["state"] == "running"].tolist())  # before the path loads: "open"
    return OpenLoop(cut_deviation(truth), said, loop, injected)


def test_a_local_calibration_takes_the_robots_error_out_of_a_cut_without_the_tracker(  # type: ignore[no-untyped-def]
    rtctl_cell, rtctl_daemon, tmp_path: Path
) -> None:
    planned = rtctl(
        "calibrate", "local", "plan", "--path", EXAMPLE, "--poses", str(POSES),
        "--out", str(tmp_path / "plan.json"), "--krl", str(tmp_path / "krl"),
    )  # fmt: skip
    assert planned.returncode == 0, planned.stderr
    poses = [",".join(map(str, p)) for p in read_local_poses(tmp_path / "krl" / "rtctl_local.dat")]
    assert len(poses) == POSES

    # The plan's program on the robot; the daemon idle, answering; one capture for all poses.
    xml = parse_ethernet_config(XML)
    rsi = {"with_stop": True, "sentype": xml.sentype}
    cell = rtctl_cell(
        *shared_machine_cell("--rsi-config", str(XML), "--ptp-s", "0.3", "--capture-poses", *poses),
        max_seconds=240.0,
    )
    daemon = rtctl_daemon(cell, config=shared_machine_config({"rsi": rsi}))
    daemon.wait_connected()
    pairs = tmp_path / "pairs.csv"
    captured = rtctl(
        "calibrate", "local", "capture", "--plan", str(tmp_path / "plan.json"), "--out", str(pairs),
        "--socket", str(daemon.socket), timeout_s=180.0,
    )  # fmt: skip
    assert captured.returncode == 0, captured.stderr
    assert f"row {POSES} of {POSES}" in captured.stdout
    st = cell.request("stats")
    assert st["movecorr_stops"] == POSES and st["rsi_timeouts"] == 0
    daemon.stop()
    cell.stop()

    # The fit, through the frames the tracker-guided cut uses (the twin's tracker stands at the
    # base here: the default test config's frames are right), and the compensated path.
    config = tmp_path / "rtctl.toml"
    config.write_text('[frames]\ncalibrated_by = "the test cell: the tracker at the base frame"\n')
    fitted = rtctl(
        "calibrate", "local", "fit", "--pairs", str(pairs), "--plan", str(tmp_path / "plan.json"),
        "--config", str(config), "--out", str(tmp_path / "local.json"),
    )  # fmt: skip
    assert fitted.returncode == 0, fitted.stderr
    held_out = float(re.search(r"held out \(leave-one-out\) ([\d.]+) mm RMS", fitted.stdout).group(1))  # type: ignore[union-attr]
    compensated = str(tmp_path / "compensated.path")
    applied = rtctl(
        "calibrate", "local", "apply", EXAMPLE, "--local", str(tmp_path / "local.json"), "--out", compensated
    )
    assert applied.returncode == 0, applied.stderr

    # Open loop, as compensated: the twin's true tool against the nominal line.  Uncompensated,
    # the tool carries the twin's injected error (the demo's air pass, tests/hil/test_demo_script.py;
    # the status and the recording say "uncompensated" and "open": tests/unit/runtime/test_open_loop.py).
    local = open_loop_cut(rtctl_cell, rtctl_daemon, compensated)
    # The operator is told which: the status (and the TUI from it), and every recorded cycle.
    assert (
        local.said.startswith("compensated") and "local.json" in local.said and local.loop == {"open-planned"}
    )
    a, b = float(np.linalg.norm(local.injected_yz_mm)), rms(local.deviation_mm)
    print(
        f"open loop along the thesis cut: the robot's own error {a:.4f} mm (y, z at the cut), "
        f"{b:.4f} mm RMS with the local model of {POSES} poses (held out {held_out:.4f} mm)"
    )
    assert len(local.deviation_mm) > 1000
    assert a > 0.5  # the twin's robot is off by about a millimetre at the cut
    assert b <= 0.05  # the goal, tracker-free (tracker-guided: about 0.03)
    assert held_out < 0.05
