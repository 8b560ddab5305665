"""Frame calibration: tracker → robot base, and probe → tool.

Two fits, both least squares, both refusing degenerate input with :class:`CalibrationError`:

* :func:`fit_rigid` – paired points (robot-reported TCP position in base vs. the tracker-measured
  position of a reflector at the TCP): the rotation and translation minimising Σ|R·p_tracker + t −
  p_base|² (Kabsch/Umeyama without scale, reflection excluded) → ``T_base_tracker``.
* :func:`fit_base_tracker_and_tool_probe` – paired poses (the robot's reported tool pose
  ``T_base_tool`` vs. the tracker's 6DOF probe pose ``T_tracker_probe``).  The probe sits rigidly
  on the spindle, so every pose satisfies the "robot-world / hand-eye" equation
  ``T_base_tool · X = Y · T_tracker_probe`` with X = T_tool_probe and Y = T_base_tracker.  We
  initialise X from the relative motions (A_j⁻¹A_i·X = X·B_j⁻¹B_i, i.e. AX = XB: rotation by a
  Kabsch fit of the rotation axes, translation by linear least squares), Y from the average of
  A_i·X·B_i⁻¹, then refine both jointly by nonlinear least squares on probe-position (mm) and
  rotation (rad × ``rot_weight_mm_per_rad``) residuals.

Input files are CSV (see :func:`read_pairs_csv` for the columns); the result is written into the
``[frames]`` section of a TOML config with :func:`write_frames_section`.

>>> import numpy as np
>>> src = np.array([[0.0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100]])
>>> fit = fit_rigid(src, src + [10.0, 20.0, 30.0])
>>> np.round(fit.T[:3, 3], 6).tolist(), round(fit.rms_mm, 9)
([10.0, 20.0, 30.0], 0.0)
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from rtctl.csvtable import read_table
from rtctl.errors import CalibrationError
from rtctl.geometry import invert

Vec = NDArray[np.float64]


@dataclass(frozen=True)
class RigidFit:
    """``T`` maps source-frame points into the destination frame (T_dst_src, mm)."""

    T: Vec
    residuals_mm: Vec  # per point |T·src − dst|

    @property
    def rms_mm(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_mm**2)))

    @property
    def max_mm(self) -> float:
        return float(np.max(self.residuals_mm))


@dataclass(frozen=True)
class PoseFit:
    """Result of :func:`fit_base_tracker_and_tool_probe`; residuals are per pose."""

    T_base_tracker: Vec
    T_tool_probe: Vec
    position_residuals_mm: Vec
    rotation_residuals_deg: Vec

    @property
    def rms_mm(self) -> float:
        return float(np.sqrt(np.mean(self.position_residuals_mm**2)))


def _check_points(pts: Vec, name: str, source: str, min_spread_mm: float) -> None:
    """Refuse NaN, too few, coincident and collinear point sets (naming the first bad row)."""
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise CalibrationError(f"{name}: expected N×3 points, got shape {pts.shape}", source=source)
    bad = np.flatnonzero(~np.all(np.isfinite(pts), axis=1))
    if bad.size:
        raise CalibrationError(
            f"{name}: point {bad[0]} is not finite", source=source, value=pts[bad[0]].tolist()
        )
    if pts.shape[0] < 3:
        raise CalibrationError(f"{name}: need at least 3 points, got {pts.shape[0]}", source=source)
    # RMS spread along the principal axes: the 2nd one is the distance from the best-fit line.
    spread = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False) / math.sqrt(pts.shape[0])
    if spread[0] < min_spread_mm:
        raise CalibrationError(
            f"{name}: points (nearly) coincide: RMS spread {spread[0]:.3f} mm < {min_spread_mm} mm",
            source=source,
        )
    if spread[1] < min_spread_mm:
        raise CalibrationError(
            f"{name}: points are (nearly) collinear: RMS distance from their line {spread[1]:.3f} mm "
            f"< {min_spread_mm} mm; add points off that line",
            source=source,
        )


def _kabsch(src: Vec, dst: Vec) -> Vec:
    """Rotation R minimising Σ|R·src_i − dst_i|² for centred (or free) vectors; det R = +1."""
    U, _, Vt = np.linalg.svd(src.T @ dst)
    d = 1.0 if np.linalg.det(Vt.T @ U.T) > 0 else -1.0
    return np.asarray(Vt.T @ np.diag([1.0, 1.0, d]) @ U.T)


def fit_rigid(
    src_mm: ArrayLike, dst_mm: ArrayLike, *, min_spread_mm: float = 10.0, source: str = "<input>"
) -> RigidFit:
    """Least-squares rigid transform T_dst_src from paired points (no scaling)."""
    src = np.asarray(src_mm, dtype=float)
    dst = np.asarray(dst_mm, dtype=float)
    if src.shape != dst.shape:
        raise CalibrationError(f"point counts differ: {src.shape} vs {dst.shape}", source=source)
    _check_points(src, "source points", source, min_spread_mm)
    _check_points(dst, "destination points", source, min_spread_mm)
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    R = _kabsch(src - cs, dst - cd)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cd - R @ cs
    res = np.linalg.norm(src @ R.T + T[:3, 3] - dst, axis=1)
    return RigidFit(T=T, residuals_mm=res)


def _se3(p: Vec) -> Vec:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(p[:3]).as_matrix()
    T[:3, 3] = p[3:]
    return T


def _se3_params(T: Vec) -> Vec:
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_rotvec(), T[:3, 3]])


def _rotvec(R: Vec) -> Vec:
    return np.asarray(Rotation.from_matrix(R).as_rotvec())


def fit_base_tracker_and_tool_probe(
    T_base_tool: Sequence[Vec],
    T_tracker_probe: Sequence[Vec],
    *,
    min_rotation_deg: float = 5.0,
    min_spread_mm: float = 10.0,
    rot_weight_mm_per_rad: float = 1000.0,
    source: str = "<input>",
) -> PoseFit:
    """Solve T_base_tool_i · T_tool_probe = T_base_tracker · T_tracker_probe_i (all mm) jointly."""
    A = [np.asarray(T, dtype=float) for T in T_base_tool]
    B = [np.asarray(T, dtype=float) for T in T_tracker_probe]
    if len(A) != len(B):
        raise CalibrationError(f"pose counts differ: {len(A)} robot vs {len(B)} tracker", source=source)
    if len(A) < 3:
        raise CalibrationError(f"need at least 3 poses, got {len(A)}", source=source)
    for i, (a, b) in enumerate(zip(A, B, strict=True)):
        if a.shape != (4, 4) or b.shape != (4, 4) or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise CalibrationError(f"pose {i} is not a finite 4×4 transform", source=source)
    _check_points(np.array([b[:3, 3] for b in B]), "probe positions", source, min_spread_mm)
    n = len(A)
    pairs = [(0, j) for j in range(1, n)] + [(i, i + 1) for i in range(1, n - 1)]
    alpha = np.array([_rotvec((invert(A[j]) @ A[i])[:3, :3]) for i, j in pairs])
    beta = np.array([_rotvec((invert(B[j]) @ B[i])[:3, :3]) for i, j in pairs])
    # AX = XB needs rotations about at least two different axes, or X is not determined.
    spread = np.linalg.svd(alpha, compute_uv=False) / math.sqrt(len(pairs))
    if math.degrees(spread[1]) < min_rotation_deg:
        raise CalibrationError(
            "poses rotate about a single axis only "
            f"(second rotation spread {math.degrees(spread[1]):.2f} deg "
            f"< {min_rotation_deg} deg): add poses tilted about another axis",
            source=source,
        )
    R_X = _kabsch(beta, alpha)  # α = R_X·β
    M, rhs = [], []
    for i, j in pairs:
        Aij, Bij = invert(A[j]) @ A[i], invert(B[j]) @ B[i]
        M.append(Aij[:3, :3] - np.eye(3))
        rhs.append(R_X @ Bij[:3, 3] - Aij[:3, 3])
    t_X = np.linalg.lstsq(np.vstack(M), np.concatenate(rhs), rcond=None)[0]
    X0 = np.eye(4)
    X0[:3, :3], X0[:3, 3] = R_X, t_X
    Ys = [a @ X0 @ invert(b) for a, b in zip(A, B, strict=True)]
    Y0 = np.eye(4)
    Y0[:3, :3] = _kabsch(np.eye(3), np.sum([Y[:3, :3] for Y in Ys], axis=0))  # nearest rotation to the mean
    Y0[:3, 3] = np.mean([Y[:3, 3] for Y in Ys], axis=0)

    def residuals(p: Vec) -> Vec:
        X, Y = _se3(p[:6]), _se3(p[6:])
        out = []
        for a, b in zip(A, B, strict=True):
            L, Rr = a @ X, Y @ b
            out.append(L[:3, 3] - Rr[:3, 3])
            out.append(rot_weight_mm_per_rad * _rotvec(L[:3, :3].T @ Rr[:3, :3]))
        return np.concatenate(out)

    sol = least_squares(residuals, np.concatenate([_se3_params(X0), _se3_params(Y0)]), method="lm")
    X, Y = _se3(sol.x[:6]), _se3(sol.x[6:])
    r = sol.fun.reshape(n, 2, 3)
    return PoseFit(
        T_base_tracker=Y,
        T_tool_probe=X,
        position_residuals_mm=np.linalg.norm(r[:, 0], axis=1),
        rotation_residuals_deg=np.degrees(np.linalg.norm(r[:, 1], axis=1) / rot_weight_mm_per_rad),
    )


# -- CSV input ---------------------------------------------------------------------------------

POINT_COLUMNS = ("robot_x_mm", "robot_y_mm", "robot_z_mm", "tracker_x_mm", "tracker_y_mm", "tracker_z_mm")
JOINT_COLUMNS = tuple(f"robot_a{i}_deg" for i in range(1, 7))
POSE_COLUMNS = (
    "robot_a_deg",
    "robot_b_deg",
    "robot_c_deg",
    "tracker_qw",
    "tracker_qx",
    "tracker_qy",
    "tracker_qz",
)


@dataclass(frozen=True)
class PairsData:
    """Rows of a pairs CSV.  ``line`` is the 1-based file line of each row (for error messages)."""

    source: str
    line: list[int]
    robot_mm: Vec  # (N, 3) robot-reported TCP position in base
    tracker_mm: Vec  # (N, 3) tracker-measured position in the tracker frame
    robot_abc_deg: Vec | None  # (N, 3) robot-reported tool orientation (pose mode)
    tracker_quat_wxyz: Vec | None  # (N, 4) probe orientation in the tracker frame (pose mode)
    # (N, 6) the robot's joint angles (``rtctl calibrate capture`` records them): kept for a
    # robot-model identification, not used by the frame fits.
    robot_joints_deg: Vec | None = None

    @property
    def has_poses(self) -> bool:
        return self.robot_abc_deg is not None


def read_pairs_csv(path: str) -> PairsData:
    """Read a pairs CSV: a header line, then one row per measurement; ``#`` lines and blanks skipped.

    Columns (any order, comma-separated, header names exact):

    * always: ``robot_x_mm, robot_y_mm, robot_z_mm`` (robot-reported TCP position, base frame) and
      ``tracker_x_mm, tracker_y_mm, tracker_z_mm`` (tracker-measured position, tracker frame);
    * pose mode, all seven or none: ``robot_a_deg, robot_b_deg, robot_c_deg`` (robot-reported tool
      orientation, KUKA A/B/C) and ``tracker_qw, tracker_qx, tracker_qy, tracker_qz`` (probe
      orientation); with them the tracker position is the probe's origin;
    * optional, all six or none: ``robot_a1_deg`` … ``robot_a6_deg`` (the robot's joint angles);
    * optional ``id`` (any text, for the operator).
    """
    table = read_table(path, "pairs file", {*POINT_COLUMNS, *POSE_COLUMNS, *JOINT_COLUMNS, "id"})
    header, at = table.header, table.header_line
    table.require(POINT_COLUMNS)
    n_pose = sum(name in header for name in POSE_COLUMNS)
    if n_pose not in (0, len(POSE_COLUMNS)):
        missing = next(c for c in POSE_COLUMNS if c not in header)
        raise CalibrationError("pose mode needs all orientation columns", source=path, line=at, field=missing)
    n_joint = sum(name in header for name in JOINT_COLUMNS)
    if n_joint not in (0, len(JOINT_COLUMNS)):
        missing = next(c for c in JOINT_COLUMNS if c not in header)
        raise CalibrationError("joint angles need all six columns", source=path, line=at, field=missing)
    wanted = [c for c in (*POINT_COLUMNS, *POSE_COLUMNS, *JOINT_COLUMNS) if c in header]
    data = table.numbers(wanted)
    lines = table.lines
    pose = POSE_COLUMNS[0] in wanted
    joints = JOINT_COLUMNS[0] in wanted
    if pose:
        qn = np.linalg.norm(data[:, 9:13], axis=1)
        bad = np.flatnonzero(np.abs(qn - 1.0) > 1e-3)
        if bad.size:
            raise CalibrationError(
                "quaternion is not unit length",
                source=path,
                line=lines[bad[0]],
                field="tracker_qw..qz",
                value=round(float(qn[bad[0]]), 6),
            )
    return PairsData(
        source=path,
        line=lines,
        robot_mm=data[:, 0:3],
        tracker_mm=data[:, 3:6],
        robot_abc_deg=data[:, 6:9] if pose else None,
        tracker_quat_wxyz=data[:, 9:13] if pose else None,
        robot_joints_deg=data[:, -6:] if joints else None,
    )


# -- TOML output -------------------------------------------------------------------------------


def format_pose(pose: ArrayLike) -> str:
    """TOML array ``[x_mm, y_mm, z_mm, a_deg, b_deg, c_deg]``, µm / 10⁻⁵° resolution."""
    p = [float(v) for v in np.asarray(pose, dtype=float).reshape(6)]
    return "[" + ", ".join([f"{v:.4f}" for v in p[:3]] + [f"{v:.5f}" for v in p[3:]]) + "]"


_HEADER = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-]+)\s*\]\s*(#.*)?$")


def _section(line: str) -> str | None:
    m = _HEADER.match(line)
    return m[1] if m else None


def _bracket_depth(line: str) -> int:
    code = line.split("#", 1)[0]
    return code.count("[") - code.count("]")


def write_frames_section(path: str, values: Mapping[str, ArrayLike | str], *, comment: str = "") -> None:
    """Set keys (e.g. ``T_base_tracker``) in the ``[frames]`` section of a TOML file, in place.

    A plain text edit: other sections, keys and comments are kept byte for byte; an existing key
    (even a multi-line array) is replaced, a missing key is added at the end of ``[frames]``, a
    missing section is appended to the file.  The result is parsed back to make sure it is TOML.
    """
    suffix = f"  # {comment}" if comment else ""
    new = {
        k: f"{k} = {json.dumps(v) if isinstance(v, str) else format_pose(v)}{suffix}"
        for k, v in values.items()
    }
    write_section(path, "frames", new)


def write_section(path: str, section: str, new: Mapping[str, str]) -> None:
    """Set keys in the ``[section]`` of a TOML file, in place (see :func:`write_frames_section`);
    ``new`` maps each key to its whole line."""
    import tomllib

    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except FileNotFoundError:
        lines = []
    except OSError as exc:
        raise CalibrationError(f"cannot read config: {exc.strerror}", source=path) from exc
    start = next((i for i, ln in enumerate(lines) if _section(ln) == section), None)
    if start is None:
        lines += ([""] if lines and lines[-1].strip() else []) + [f"[{section}]", *new.values()]
    else:
        end = next((i for i in range(start + 1, len(lines)) if _section(lines[i]) is not None), len(lines))
        body, out, done, i = lines[start + 1 : end], [], set(), 0
        while i < len(body):
            key = body[i].split("=", 1)[0].strip() if "=" in body[i] else ""
            if key in new:
                depth = _bracket_depth(body[i])
                while depth > 0 and i + 1 < len(body):  # swallow the rest of a multi-line array
                    i += 1
                    depth += _bracket_depth(body[i])
                out.append(new[key])
                done.add(key)
            else:
                out.append(body[i])
            i += 1
        k = len(out)
        while k > 0 and not out[k - 1].strip():  # new keys go after the last line of the section
            k -= 1
        out = out[:k] + [new[key] for key in new if key not in done] + out[k:]
        lines = lines[: start + 1] + out + lines[end:]
    text = "\n".join(lines) + "\n"
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"config would not be valid TOML after the edit: {exc}", source=path) from exc
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
