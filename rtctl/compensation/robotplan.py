"""The robot's predicted error along a plan's path, for a cut without the tracker (issue 31).

A :class:`RobotKit` is what a local calibration measured (docs/local-calibration.md): the local
model of the robot's kinematic error (``rtctl calibrate local fit``), the robot model with the
arm's identified stiffness (``rtctl calibrate stiffness``) and, once measured on a tracker-guided
cut (:func:`measured_force_scale`), the cut's force on the arm against the force model's.
:meth:`RobotKit.compensate` adds to a plan's path (the part's offsets) the robot's predicted
error: the local model's, and the arm's deflection under the planner's force along the path
(rtctl/compensation/toolload.py).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.compensation.materials import CuttingCoefficients
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.toolload import (
    contact_half_arc_mm,
    full_engagement_force_n,
    full_engagement_x_mm,
    tool_force_n,
)
from rtctl.errors import RtctlError
from rtctl.examples import PLATE_X_MM, TOOL_DOWN_ABC_DEG
from rtctl.path import ToolPath
from rtctl.robot.localcal import LocalModel, arm_deflection, robot_compensated
from rtctl.robot.model import THESIS_HOME_Q_DEG, RobotModel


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
        self,
        path: ToolPath,
        inputs: PlanInputs,
        coefficients: CuttingCoefficients,
        *,
        plate_x_mm: tuple[float, float] = PLATE_X_MM,
        allow_extrapolation: bool = False,
        out_name: str = "",
    ) -> tuple[ToolPath, np.ndarray]:
        """``path`` (base frame, the part's offsets in it) with the robot's predicted error taken
        out, for ``rtctl run`` with feedback off, and the offsets added (N, 6).  The cut is
        ``inputs``' (tool, engagement) over the plate's ``plate_x_mm``."""
        force = tool_force_n(path.commanded_mm_deg[:, :3], plate_x_mm, inputs.tool, inputs.cut, coefficients)
        force *= 1.0 if self.force_scale is None else np.asarray(self.force_scale)
        top = force[np.argmax(np.linalg.norm(force, axis=1))]
        return robot_compensated(
            path,
            self.model,
            str(self.local_file),
            deflection_mm=arm_deflection(self.robot, force),
            force_note={
                "predicted_peak_n": [round(float(v), 1) for v in top],
                "per_point": True,
                "scale_measured": None if self.force_scale is None else list(self.force_scale),
            },
            allow_extrapolation=allow_extrapolation,
            out_name=out_name,
        )


def measured_force_scale(
    kit: RobotKit,
    recording: Path,
    inputs: PlanInputs,
    coefficients: CuttingCoefficients,
    actual_doc_mm: float,
    plate_x_mm: tuple[float, float] = PLATE_X_MM,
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
    from rtctl.recording import cut_stretches, load_recording

    cols = load_recording(recording)
    x_all = cols["sp_x"]
    # The last pass along +X over the whole plate: the cut (its retract runs back along -X).
    passes = [
        (a, b) for a, b in cut_stretches(cols) if x_all[a] < plate_x_mm[0] and x_all[b - 1] > plate_x_mm[1]
    ]
    if not passes:
        raise RtctlError(f"{recording}: no cut pass over the plate to measure the force on")
    a, b = passes[-1]
    sp = np.stack([cols[f"sp_{k}"][a:b] for k in "xyz"], axis=1)
    m = np.stack([cols[f"m_{k}"][a:b] for k in "xyz"], axis=1)
    corr = np.stack([cols[f"corr_{k}"][a:b] for k in "xyz"], axis=1)
    h = m - np.cumsum(corr, axis=0) - kit.model.error_mm(sp)
    x = sp[:, 0]
    half_arc = contact_half_arc_mm(actual_doc_mm, inputs.tool.radius_mm)
    lo, hi = full_engagement_x_mm(plate_x_mm, actual_doc_mm, inputs.tool.radius_mm)
    ok = np.all(np.isfinite(h), axis=1)
    air = ok & (x < plate_x_mm[0] - half_arc - 5.0) & (x > x[0] + 5.0)
    full = ok & (x > lo) & (x < hi)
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
    f_model = full_engagement_force_n(inputs.tool, cut, coefficients)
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
