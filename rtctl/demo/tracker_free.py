"""The demo's cut without the tracker (issue 31): the robot's own error learnt once per run, as on a
cell that borrows a tracker for the calibration and then cuts without it.

:func:`calibrate_robot`, before the plates, through the product's own commands
(docs/local-calibration.md):

1. ``rtctl calibrate local plan`` around the thesis cut, and its robot program (rtctl_local.dat);
2. the twin's KRC4 running that program (``rtctl sim cell --capture-poses``, the poses read back
   from the written .dat), the daemon idle, and ``rtctl calibrate local capture``;
3. ``rtctl calibrate local fit`` through the cell file's ``[frames]``: the twin's tracker stands at
   the base frame, so the default frames are the calibrated ones;
4. ``rtctl sim load-cell`` on the cell's arm (a load cell and the tracker, with their errors) and
   ``rtctl calibrate stiffness`` into the same cell file.

:meth:`RobotKit.compensate` then takes a plan's path (the part's offsets) and adds the robot's
predicted error: the local model's, and the arm's deflection, with the identified stiffness,
under the planner's predicted cutting force (rtctl/compensation/toolload.py).  The twin's robot
(its kinematic error, its arm's stiffness and hysteresis) is never read: only what the commands
measured.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

from rtctl.compensation.robotplan import RobotKit
from rtctl.errors import RtctlError
from rtctl.examples import thesis_cut_path
from rtctl.path import save_path
from rtctl.pathio.krllocal import read_local_poses
from rtctl.robot.localcal import load_local
from rtctl.testing.procs import CellProcess, DaemonProcess, free_port

KIT = Path(__file__).resolve().parents[2] / "krl"  # the robot-side kit, beside the package
RSI_XML = KIT / "rtctl_relative_ethernet.xml"
POSES = 24  # the budget is 50; 24 hold its 0.05 mm along the cut (tests/hil)
PTP_S = 0.3  # the twin's PTP move between poses: short, the capture waits for it to settle
LOAD_CELL_SEED = 7  # the load cell's and the tracker's errors in the stiffness measurement


def _rtctl(*args: str, timeout_s: float = 120.0) -> str:
    r = subprocess.run(
        [sys.executable, "-m", "rtctl.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )
    if r.returncode != 0:
        raise RtctlError(f"rtctl {' '.join(args[:3])} failed: {r.stderr.strip()[-1500:]}")
    return r.stdout


def _figure(text: str, after: str) -> float:
    """The number printed after ``after`` (the commands' own report lines)."""
    i = text.find(after)
    if i < 0:
        raise RtctlError(f"no {after!r} in the command's report:\n{text}")
    return float(text[i + len(after) :].split()[0])


def calibrate_robot(
    work: Path, cell_seed: int, desired_doc_mm: float, say: Callable[[str], None]
) -> RobotKit:
    """Steps 1-4 of the module docstring, in ``work``; what they measured."""
    from rtctl.rsi_config import parse_ethernet_config
    from rtctl.runtime.config import load_config
    from rtctl.runtime.robotsetup import robot_model

    work.mkdir(parents=True, exist_ok=True)
    path_file, plan, krl = work / "cut.path", work / "plan.json", work / "krl"
    save_path(thesis_cut_path(desired_doc_mm), path_file)
    say(f"local calibration: {POSES} poses around the thesis cut, one tracker pair each")
    _rtctl("calibrate", "local", "plan", "--path", str(path_file), "--poses", str(POSES),
           "--out", str(plan), "--krl", str(krl))  # fmt: skip
    poses = [",".join(map(str, p)) for p in read_local_poses(krl / "rtctl_local.dat")]

    xml = parse_ethernet_config(RSI_XML)
    rsi_port = free_port(kind=2)
    pairs = work / "pairs.csv"
    pairs.unlink(missing_ok=True)  # a capture goes on from an existing file's rows: start afresh
    cell_args = ("--cell-seed", str(cell_seed), "--rsi-config", str(RSI_XML), "--ptp-s", f"{PTP_S:g}")
    with CellProcess(work, rsi_port, *cell_args, "--capture-poses", *poses, max_seconds=600) as cell:
        daemon_cfg = {"rsi": {"with_stop": True, "sentype": xml.sentype}}
        with DaemonProcess(work, rsi_port, cell.tracker_port, config=daemon_cfg, name="capture") as daemon:
            _rtctl("calibrate", "local", "capture", "--plan", str(plan), "--out", str(pairs),
                   "--socket", str(daemon.socket), timeout_s=600.0)  # fmt: skip
            daemon.stop()

    config = work / "cell.toml"
    config.write_text(
        '[frames]\ncalibrated_by = "the twin: its tracker stands at the base frame (rtctl sim cell)"\n',
        encoding="utf-8",
    )
    local = work / "local.json"
    fit = _rtctl("calibrate", "local", "fit", "--pairs", str(pairs), "--plan", str(plan),
                 "--config", str(config), "--out", str(local))  # fmt: skip
    loads = work / "loads.csv"
    _rtctl(
        "sim", "load-cell", "--cell-seed", str(cell_seed), "--seed", str(LOAD_CELL_SEED), "--out", str(loads)
    )
    stiff = _rtctl("calibrate", "stiffness", "--loads", str(loads), "--config", str(config))
    robot = robot_model(load_config(config).robot)
    if robot is None:
        raise RtctlError(f"{config}: no robot model to deflect")
    report = {
        "poses": POSES,
        "held_out_rms_mm": _figure(fit, "held out (leave-one-out) "),
        "fit_text": fit.strip(),
        "stiffness_text": stiff.strip(),
    }
    say(f"local calibration: held out {report['held_out_rms_mm']:.4f} mm RMS; stiffness identified")
    return RobotKit(local, load_local(local), robot, config, report)
