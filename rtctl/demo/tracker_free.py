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
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.compensation.materials import CuttingCoefficients
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.toolload import tool_force_n
from rtctl.errors import RtctlError
from rtctl.examples import PLATE_X_MM, TOOL_DOWN_ABC_DEG, thesis_cut_path
from rtctl.path import ToolPath, save_path
from rtctl.pathio.krllocal import read_local_poses
from rtctl.robot.localcal import LocalModel, arm_deflection, load_local, robot_compensated
from rtctl.robot.model import THESIS_HOME_Q_DEG, RobotModel
from rtctl.testing.procs import CellProcess, DaemonProcess, free_port

KIT = Path(__file__).resolve().parents[2] / "krl"  # the robot-side kit, beside the package
RSI_XML = KIT / "rtctl_relative_ethernet.xml"
POSES = 24  # the budget is 50; 24 hold its 0.05 mm along the cut (tests/hil)
PTP_S = 0.3  # the twin's PTP move between poses: short, the capture waits for it to settle
LOAD_CELL_SEED = 7  # the load cell's and the tracker's errors in the stiffness measurement


@dataclass(frozen=True)
class RobotKit:
    """What the calibration measured: the local model and the robot model with the identified
    stiffness, and the figures it printed."""

    local_file: Path
    model: LocalModel
    robot: RobotModel
    config_file: Path  # the cell file: [frames] and the identified [robot] stiffness
    report: dict[str, Any]
    # The cut's force as the calibration cut measured it, over the force model's, per base axis:
    # None until measured (:func:`measured_force_scale`); then the model's force is scaled by it.
    force_scale: tuple[float, float, float] | None = None

    def compensate(
        self, path: ToolPath, inputs: PlanInputs, coefficients: CuttingCoefficients, out: Path
    ) -> ToolPath:
        """``path`` (base frame, the part's offsets in it) with the robot's predicted error taken
        out, for ``rtctl run`` with feedback off; written to ``out``."""
        force = tool_force_n(path.commanded_mm_deg[:, :3], PLATE_X_MM, inputs.tool, inputs.cut, coefficients)
        force *= 1.0 if self.force_scale is None else np.asarray(self.force_scale)
        top = force[np.argmax(np.linalg.norm(force, axis=1))]
        compensated, _off = robot_compensated(
            path,
            self.model,
            str(self.local_file),
            deflection_mm=arm_deflection(self.robot, force),
            force_note={
                "predicted_peak_n": [round(float(v), 1) for v in top],
                "per_point": True,
                "scale_measured": self.force_scale,
            },
            out_name=str(out),
        )
        save_path(compensated, out)
        return compensated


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
    work: Path, cell_seed: int, desired_doc_mm: float, say: Any, timeout_cycles: int | None = None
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
    extra = ("--timeout-cycles", str(timeout_cycles)) if timeout_cycles else ()
    cell_args = ("--cell-seed", str(cell_seed), "--rsi-config", str(RSI_XML), "--ptp-s", f"{PTP_S:g}")
    with CellProcess(work, rsi_port, *extra, *cell_args, "--capture-poses", *poses, max_seconds=600) as cell:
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


def measured_force_scale(
    kit: RobotKit,
    recording: Path,
    inputs: PlanInputs,
    coefficients: CuttingCoefficients,
    actual_doc_mm: float,
) -> tuple[tuple[float, float, float], dict[str, Any]]:
    """The calibration cut's force on the arm, over the force model's at the depth it cut: from the
    tracker-guided cut's recording (the last cut pass in it), as a user measures it.

    With feedback on, the loop holds the measured tool on the path, so what it added to the
    feed-forward is the robot's error there: the local model's kinematic error, and the arm's
    deflection under the cut.  In ``#RELATIVE`` mode the reply is the cycle's increment, so
    ``m_k − Σ corr`` over the pass moves with (kinematic error + deflection) alone; its change from
    the air before the plate, less the local model's change, is the deflection; the force it says
    is C⁻¹ d (C the identified compliance at the middle of the cut).  The scale, per axis, is that
    over the force model's: the planner's force model is fitted from slotting and may be off, in
    size and in direction, at the cut's small chips.
    """
    from rtctl.recording import load_recording

    cols = load_recording(recording)
    run = (cols["phase"] == "cut") & (cols["state"] == "running")
    edges = np.flatnonzero(np.diff(np.concatenate([[0], run.astype(int), [0]])))
    x_all = cols["sp_x"]
    # The last pass along +X over the whole plate: the cut (its retract runs back along -X).
    passes = [
        (int(a), int(b))
        for a, b in zip(edges[::2], edges[1::2], strict=True)
        if x_all[a] < PLATE_X_MM[0] and x_all[b - 1] > PLATE_X_MM[1]
    ]
    if not passes:
        raise RtctlError(f"{recording}: no cut pass over the plate to measure the force on")
    a, b = passes[-1]
    sp = np.stack([cols[f"sp_{k}"][a:b] for k in "xyz"], axis=1)
    m = np.stack([cols[f"m_{k}"][a:b] for k in "xyz"], axis=1)
    corr = np.stack([cols[f"corr_{k}"][a:b] for k in "xyz"], axis=1)
    h = m - np.cumsum(corr, axis=0) - kit.model.error_mm(sp)
    x = sp[:, 0]
    half_arc = float(np.sqrt(actual_doc_mm * (2.0 * inputs.tool.radius_mm - actual_doc_mm)))
    ok = np.all(np.isfinite(h), axis=1)
    air = ok & (x < PLATE_X_MM[0] - half_arc - 5.0) & (x > x[0] + 5.0)
    full = ok & (x > PLATE_X_MM[0] + half_arc + 5.0) & (x < PLATE_X_MM[1] - half_arc - 5.0)
    if air.sum() < 20 or full.sum() < 50:
        raise RtctlError(
            f"{recording}: too few measured cycles in air ({air.sum()}) or in the cut ({full.sum()})"
        )
    d = h[full] - h[air].mean(axis=0)
    mid = np.array([float(np.median(x[full])), *np.median(sp[full, 1:], axis=0)])
    scale, info = force_scale(kit, d.mean(axis=0), mid, inputs, coefficients, actual_doc_mm)
    return scale, info | {"cycles": int(full.sum())}


def force_scale(
    kit: RobotKit,
    deflection_mm: np.ndarray,
    where_mm: np.ndarray,
    inputs: PlanInputs,
    coefficients: CuttingCoefficients,
    actual_doc_mm: float,
) -> tuple[tuple[float, float, float], dict[str, Any]]:
    """The force that the measured mean ``deflection_mm`` (3,) says, C⁻¹ d with the kit's
    identified compliance at ``where_mm``, over the force model's at the depth the cut removed:
    a factor per base axis."""
    cut = replace(inputs.cut, radial_depth_mm=actual_doc_mm)
    inside = (PLATE_X_MM[0] - 1e3, PLATE_X_MM[1] + 1e3)  # the full engagement's force
    f_model = tool_force_n(np.asarray(where_mm, float)[None, :], inside, inputs.tool, cut, coefficients)[0]
    pose = np.array([*where_mm, *TOOL_DOWN_ABC_DEG])
    q = kit.robot.inverse_kinematics(pose, np.asarray(THESIS_HOME_Q_DEG, float))
    compliance = kit.robot.cartesian_compliance_mm_per_N(q)
    d = np.asarray(deflection_mm, float)
    f_seen = np.linalg.solve(compliance, d)
    if np.any(np.abs(f_model) < 1.0) or np.any(f_seen * f_model <= 0.0):
        raise RtctlError(
            f"the arm's deflection in the calibration cut, {np.round(d, 4).tolist()} mm, says a force "
            f"of {np.round(f_seen, 1).tolist()} N on the tool, not along the force model's "
            f"{np.round(f_model, 1).tolist()} N: is the recording that of the cut?"
        )
    ratio = f_seen / f_model
    scale = (float(ratio[0]), float(ratio[1]), float(ratio[2]))
    info = {
        "force_scale": [round(v, 3) for v in scale],
        "model_force_n": [round(float(v), 1) for v in f_model],
        "measured_force_n": [round(float(v), 1) for v in f_seen],
        "measured_deflection_mm": [round(float(v), 4) for v in d],
        "model_deflection_mm": [round(float(v), 4) for v in compliance @ f_model],
    }
    return scale, info
