"""A local calibration: the robot's tool-position error, measured over a small box around the path.

An uncalibrated robot is off by about a millimetre in absolute position, and the error is a smooth
function of the pose (link lengths, axis directions and joint zeros that differ from the nominal
model).  Over a machining volume of some 100 mm it changes slowly, so a low-order function of the
tool position, fitted to a few tens of tracker measurements inside that volume, predicts it to a
few micrometres (the thesis's §5.3: "a local calibration within a small machining volume").

* :func:`plan_poses` spreads N poses over the path's bounding box plus a margin (a Halton
  sequence: space-filling, and the same plan every time), each with the orientation of the
  path point nearest to it, ordered so that the robot moves between near neighbours, and checks
  every pose for reach, joint limits and singularity on the nominal robot model.
* :func:`fit_local` fits the error e = (tracker-measured tool position) − (robot-reported tool
  position), both in the base frame, as a full quadratic in the box's normalised coordinates (10
  terms per axis: the smallest form that bends; the error's curvature over 100 mm is what
  separates it from the frame calibration's rigid offset).  It reports the fit's residual and
  the leave-one-out residual, each pose predicted by a fit without it: the held-out check.
* :meth:`LocalModel.compensate` moves path points so that the robot, which lands at
  p + e(p) when told p, lands on the path; outside the calibrated box it refuses, naming the
  point and its distance.

The form is Cartesian and generic on purpose: it knows nothing of how the error arises, so it
learns the twin's robot (sim/robot_error.py) only as it would learn a real one, from measurements.
Orientation errors are not modelled: the tool-tip position is what the cut sees, and the tip's
error includes what the orientation error does to it at the measured TCP.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import qmc

from rtctl.errors import CalibrationError
from rtctl.path import ROBOT_LOCAL, ToolPath
from rtctl.robot.model import THESIS_HOME_Q_DEG, RobotModel
from rtctl.robot.pathcheck import PathPointError, check_path

Vec = NDArray[np.float64]

FORMAT = "rtctl-robot-local/1"
N_TERMS = 10  # 1, x, y, z, x², y², z², xy, xz, yz
# A fit needs more poses than terms, and the held-out check needs some over that: with fewer the
# leave-one-out residual is dominated by the fit's own leverage and says nothing.
MIN_POSES = N_TERMS + 5
DEFAULT_MARGIN_MM = 10.0
# Points this far outside the calibrated box are still inside: the robot's own resolution.
INSIDE_TOLERANCE_MM = 0.5


def _basis(u: Vec) -> Vec:
    """(N, 10) the quadratic's terms at normalised positions u (N, 3)."""
    x, y, z = u[:, 0], u[:, 1], u[:, 2]
    one = np.ones_like(x)
    return np.stack([one, x, y, z, x * x, y * y, z * z, x * y, x * z, y * z], axis=1)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the robot's base frame, mm."""

    lo_mm: Vec
    hi_mm: Vec

    @property
    def center_mm(self) -> Vec:
        return (self.lo_mm + self.hi_mm) / 2

    @property
    def half_mm(self) -> Vec:
        return (self.hi_mm - self.lo_mm) / 2

    def normalised(self, p_mm: ArrayLike) -> Vec:
        return (np.atleast_2d(np.asarray(p_mm, float)) - self.center_mm) / self.half_mm

    def outside_mm(self, p_mm: ArrayLike) -> Vec:
        """(N,) how far each point lies outside the box (0 inside)."""
        p = np.atleast_2d(np.asarray(p_mm, float))
        d = np.maximum(self.lo_mm - p, 0.0) + np.maximum(p - self.hi_mm, 0.0)
        return np.asarray(np.linalg.norm(d, axis=1), float)


def path_box(points_mm: ArrayLike, margin_mm: float = DEFAULT_MARGIN_MM) -> Box:
    """The path's bounding box grown by ``margin_mm`` on every side (so a straight path still has
    a volume to fit over, and a compensated point that moved a millimetre stays inside)."""
    if not (math.isfinite(margin_mm) and margin_mm > 0):
        raise CalibrationError(
            "the box margin must be a positive number of mm", field="margin_mm", value=margin_mm
        )
    p = np.asarray(points_mm, float)[:, :3]
    return Box(p.min(axis=0) - margin_mm, p.max(axis=0) + margin_mm)


@dataclass(frozen=True)
class PosePlan:
    box: Box
    poses_mm_deg: Vec  # (N, 6) x y z a b c in the base frame, in the order the robot visits them
    q_deg: Vec  # (N, 6) the nominal model's joint solution at each (what the checks passed on)


def plan_poses(
    robot: RobotModel,
    path_mm_deg: ArrayLike,
    n_poses: int,
    q_seed_deg: ArrayLike,
    margin_mm: float = DEFAULT_MARGIN_MM,
    sigma_min_limit: float = 0.03,
) -> PosePlan:
    """N poses spread over the path's box; every one checked on ``robot`` (refused naming it)."""
    path = np.asarray(path_mm_deg, float)
    if n_poses < MIN_POSES:
        raise CalibrationError(
            f"a local calibration needs at least {MIN_POSES} poses ({N_TERMS} terms per axis and a "
            "held-out check)",
            field="poses",
            value=n_poses,
        )
    box = path_box(path, margin_mm)
    unit = qmc.Halton(d=3, scramble=False).random(n_poses + 1)[1:]  # the first Halton point is 0
    pos = box.lo_mm + unit * (box.hi_mm - box.lo_mm)
    nearest = np.argmin(np.linalg.norm(pos[:, None, :] - path[None, :, :3], axis=2), axis=1)
    poses = np.concatenate([pos, path[nearest, 3:]], axis=1)
    # Near neighbours in turn, from the pose nearest the path's start: short PTP moves.
    order = [int(np.argmin(np.linalg.norm(pos - path[0, :3], axis=1)))]
    left = set(range(n_poses)) - set(order)
    while left:
        here = pos[order[-1]]
        nxt = min(left, key=lambda k: float(np.linalg.norm(pos[k] - here)))
        order.append(nxt)
        left.remove(nxt)
    poses = poses[order]
    try:
        report = check_path(robot, poses, q_seed_deg, sigma_min_limit=sigma_min_limit)
    except PathPointError as exc:
        x, y, z = poses[exc.index, :3]
        raise CalibrationError(
            f"pose {exc.index + 1} of the plan ({x:.1f}, {y:.1f}, {z:.1f} mm): {exc.detail}",
            field="poses",
            value=exc.kind,
        ) from exc
    return PosePlan(box, poses, report.q_deg)


@dataclass(frozen=True)
class LocalModel:
    """The fitted error field e(p), mm, over ``box``; what it was fitted on, for the report."""

    box: Box
    coef: Vec  # (10, 3): e = basis(normalised p) @ coef
    rms_fit_mm: float
    rms_loo_mm: float  # leave-one-out: each pose predicted by the fit without it
    max_loo_mm: float
    n_poses: int
    source: str = ""

    def error_mm(self, p_mm: ArrayLike) -> Vec:
        """(N, 3) the predicted tool-position error at robot-reported positions p (N, 3)."""
        return np.asarray(_basis(self.box.normalised(p_mm)) @ self.coef, float)

    def compensate(
        self,
        points_mm_deg: ArrayLike,
        allow_extrapolation: bool = False,
        deflection_mm: Callable[[Vec], Vec] | None = None,
    ) -> tuple[Vec, Vec]:
        """The points moved so the robot lands on them, and the offsets (N, 6: dx dy dz, zero
        angles).  A point outside the box is refused naming it, unless ``allow_extrapolation``
        (then the caller warns: the second value's rows there are extrapolated).
        ``deflection_mm``: the arm's deflection (N, 3) under the cut at poses (N, 6), taken out too."""
        pts = np.asarray(points_mm_deg, float)
        out = self.box.outside_mm(pts[:, :3])
        far = np.flatnonzero(out > INSIDE_TOLERANCE_MM)
        if far.size and not allow_extrapolation:
            i = int(far[0])
            raise CalibrationError(
                f"point {i} lies {out[i]:.1f} mm outside the calibrated volume "
                f"({_box_text(self.box)}); calibrate over this path's box, or --allow-extrapolation",
                field="points",
                value=i,
            )
        # Told q, the robot lands at q + e(q): q = p − e(q), a fixed point (e changes by µm over
        # the millimetre q moves, so three steps are exact to far below the robot's resolution).
        q = pts[:, :3].copy()
        for _ in range(3):
            d = 0.0 if deflection_mm is None else deflection_mm(np.concatenate([q, pts[:, 3:]], axis=1))
            q = pts[:, :3] - self.error_mm(q) - d
        offsets = np.zeros_like(pts)
        offsets[:, :3] = q - pts[:, :3]
        return pts + offsets, offsets

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "box_lo_mm": self.box.lo_mm.tolist(),
            "box_hi_mm": self.box.hi_mm.tolist(),
            "terms": "1 x y z x2 y2 z2 xy xz yz (x, y, z normalised to the box: -1..1)",
            "coef_mm": self.coef.tolist(),
            "rms_fit_mm": self.rms_fit_mm,
            "rms_leave_one_out_mm": self.rms_loo_mm,
            "max_leave_one_out_mm": self.max_loo_mm,
            "poses": self.n_poses,
            "pairs": self.source,
        }


def _box_text(box: Box) -> str:
    lo, hi = box.lo_mm, box.hi_mm
    return ", ".join(f"{a} {lo[k]:.1f}..{hi[k]:.1f}" for k, a in enumerate("xyz")) + " mm"


def fit_local(robot_mm: ArrayLike, measured_mm: ArrayLike, box: Box, source: str = "") -> LocalModel:
    """Fit e = measured − robot (both (N, 3), base frame) as a quadratic over ``box``."""
    p = np.asarray(robot_mm, float)
    e = np.asarray(measured_mm, float) - p
    n = len(p)
    if n < MIN_POSES:
        raise CalibrationError(
            f"{n} poses are too few for the local model: it has {N_TERMS} terms per axis and needs "
            f"at least {MIN_POSES} poses for a held-out check",
            source=source,
        )
    out = box.outside_mm(p)
    if np.any(out > INSIDE_TOLERANCE_MM):
        i = int(np.argmax(out))
        raise CalibrationError(
            f"row {i + 1}: the robot stood {out[i]:.1f} mm outside the plan's box ({_box_text(box)})",
            source=source,
        )
    X = _basis(box.normalised(p))
    # Poses that do not span the box (all on one plane, say) leave terms undetermined.
    sv = np.linalg.svd(X, compute_uv=False)
    if sv[-1] < 1e-6 * sv[0]:
        raise CalibrationError(
            "the poses do not spread over the box in all three directions: the quadratic is not "
            "determined (use the plan's poses)",
            source=source,
        )
    coef, *_ = np.linalg.lstsq(X, e, rcond=None)
    r = e - X @ coef
    hat = np.einsum("ij,ji->i", X, np.linalg.pinv(X))  # the leverage of each pose
    loo = r / (1.0 - hat)[:, None]
    rn, ln = np.linalg.norm(r, axis=1), np.linalg.norm(loo, axis=1)
    return LocalModel(
        box=box,
        coef=np.asarray(coef, float),
        rms_fit_mm=float(np.sqrt(np.mean(rn**2))),
        rms_loo_mm=float(np.sqrt(np.mean(ln**2))),
        max_loo_mm=float(np.max(ln)),
        n_poses=n,
        source=source,
    )


def load_local(file: str | Path) -> LocalModel:
    """Read a file :meth:`LocalModel.to_json` wrote; every problem names the file and field."""
    src = str(file)
    try:
        data = json.loads(Path(file).read_text(encoding="utf-8"))
    except OSError as exc:
        raise CalibrationError(f"cannot read the local model: {exc.strerror}", source=src) from exc
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"not a JSON file: {exc}", source=src) from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise CalibrationError(f"not a {FORMAT} file", source=src, field="format", value=got)

    def numbers(name: str, shape: tuple[int, ...]) -> Vec:
        try:
            a = np.asarray(data[name], float)
        except KeyError:
            raise CalibrationError("missing", source=src, field=name) from None
        except (TypeError, ValueError):
            raise CalibrationError("not numbers", source=src, field=name) from None
        if a.shape != shape or not np.all(np.isfinite(a)):
            raise CalibrationError(f"must be {shape} finite numbers", source=src, field=name)
        return a

    lo, hi = numbers("box_lo_mm", (3,)), numbers("box_hi_mm", (3,))
    if np.any(hi <= lo):
        raise CalibrationError(
            "the box is empty (box_hi_mm must exceed box_lo_mm)", source=src, field="box_hi_mm"
        )
    coef = numbers("coef_mm", (N_TERMS, 3))
    try:
        fit, loo, loo_max = (
            float(data[k]) for k in ("rms_fit_mm", "rms_leave_one_out_mm", "max_leave_one_out_mm")
        )
        poses = int(data["poses"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"missing or not a number: {exc}", source=src) from None
    return LocalModel(Box(lo, hi), coef, fit, loo, loo_max, poses, str(data.get("pairs", "")))


def arm_deflection(robot: RobotModel, force_n: ArrayLike) -> Callable[[Vec], Vec]:
    """The arm's deflection (N, 3, mm) at poses (N, 6) under the cut's force on the tool (N, base
    frame): one force (3,) for every pose, or one per pose (N, 3); with ``robot``'s joint stiffness."""
    force = np.asarray(force_n, float)
    if not np.all(np.isfinite(force)):
        shown = force.tolist() if force.ndim == 1 else None  # one force: name it
        raise CalibrationError("the force must be finite", field="force_n", value=shown)

    def deflection_mm(poses: Vec) -> Vec:
        f = np.broadcast_to(force, (len(poses), 3))
        out, q = np.empty((len(poses), 3)), np.asarray(THESIS_HOME_Q_DEG, float)
        for i, pose in enumerate(poses):
            q = robot.inverse_kinematics(pose, q)
            out[i] = robot.cartesian_compliance_mm_per_N(q) @ f[i]
        return out

    return deflection_mm


def robot_compensated(
    path: ToolPath,
    model: LocalModel,
    model_name: str,
    *,
    deflection_mm: Callable[[Vec], Vec] | None = None,
    force_note: object = None,
    allow_extrapolation: bool = False,
    out_name: str = "",
) -> tuple[ToolPath, Vec]:
    """``path`` with the robot's predicted error (and the arm's deflection under the cut) taken out,
    as per-point offsets added to its own; ``provenance.robot_local`` says so, and the daemon runs
    it only with feedback off.  Also the offsets (N, 6)."""
    commanded = path.commanded_mm_deg
    try:
        _moved, offsets = model.compensate(
            commanded, allow_extrapolation=allow_extrapolation, deflection_mm=deflection_mm
        )
    except CalibrationError as exc:
        raise CalibrationError(str(exc), source=path.source) from None
    before = path.point_offsets_mm_deg if path.point_offsets_mm_deg is not None else np.zeros_like(offsets)
    provenance = dict(path.provenance)
    provenance[ROBOT_LOCAL] = {
        "model": model_name,
        "force_n": force_note,
        "held_out_rms_mm": round(model.rms_loo_mm, 4),
        "offset_max_mm": round(float(np.linalg.norm(offsets[:, :3], axis=1).max()), 4),
        "mode": "open loop, compensated: run with feedback off (rtctl run --dry-run)",
    }
    out = ToolPath(
        points_mm_deg=path.points_mm_deg,
        feed_mm_min=path.feed_mm_min,
        static_offset_mm_deg=path.static_offset_mm_deg,
        point_offsets_mm_deg=before + offsets,
        provenance=provenance,
        source=out_name,
    )
    return out, offsets
