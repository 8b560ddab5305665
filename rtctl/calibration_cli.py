"""``rtctl calibrate --pairs FILE --config FILE``: fit the cell frames and write them to the config.

(``rtctl calibrate capture --out FILE`` takes the pairs: rtctl/calibration_capture.py;
``rtctl calibrate local ...`` is the local calibration: rtctl/localcal_cli.py.)

With a points-only pairs file (see :func:`rtctl.calibration.read_pairs_csv`) it fits
``T_base_tracker``; with orientation columns it fits ``T_base_tracker`` and ``T_tool_probe``
together.  It prints one residual line per row (with the file line, so a bad measurement can be
found), refuses to write if the RMS residual exceeds ``--max-rms-mm``, and otherwise writes the
``[frames]`` section of the config (other content untouched).  Errors are
:class:`~rtctl.errors.CalibrationError` naming file, line and field.
"""

from __future__ import annotations

import argparse
import datetime as dt

import numpy as np

from rtctl import calibration_capture as capture
from rtctl import localcal_cli as local
from rtctl import stiffness_cli as stiffness
from rtctl.calibration import (
    PairsData,
    fit_base_tracker_and_tool_probe,
    fit_rigid,
    format_pose,
    read_pairs_csv,
    write_frames_section,
)
from rtctl.errors import CalibrationError
from rtctl.geometry import matrix_to_pose, pose_to_matrix, quat_wxyz_to_rot


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "action",
        nargs="?",
        choices=("capture", "local", "stiffness"),
        help="capture: take one pair from the running daemon (rtctl/calibration_capture.py); "
        "local: a local calibration, to cut without the tracker (rtctl/localcal_cli.py); "
        "stiffness: the arm's joint stiffness from measured loads (rtctl/stiffness_cli.py)",
    )
    parser.add_argument("--pairs", metavar="FILE", help="CSV of robot/tracker pairs")
    parser.add_argument("--config", metavar="FILE", help="TOML config to update ([frames])")
    parser.add_argument(
        "--max-rms-mm", type=float, default=0.5, help="refuse to write above this RMS residual (default 0.5)"
    )
    parser.add_argument(
        "--min-spread-mm",
        type=float,
        default=10.0,
        help="refuse point sets closer than this to a point or a line (default 10)",
    )
    parser.add_argument("--dry-run", action="store_true", help="fit and report, do not write the config")
    capture.add_arguments(parser)
    local.add_arguments(parser)
    stiffness.add_arguments(parser)


def _fit(data: PairsData, min_spread_mm: float) -> tuple[dict[str, np.ndarray], list[str], float]:
    if not data.has_poses:
        fit = fit_rigid(data.tracker_mm, data.robot_mm, min_spread_mm=min_spread_mm, source=data.source)
        rows = [f"  line {ln:4d}: {r:8.4f} mm" for ln, r in zip(data.line, fit.residuals_mm, strict=True)]
        return {"T_base_tracker": fit.T}, rows, fit.rms_mm
    assert data.robot_abc_deg is not None and data.tracker_quat_wxyz is not None
    A, B = [], []
    for p, abc, tp, q in zip(
        data.robot_mm, data.robot_abc_deg, data.tracker_mm, data.tracker_quat_wxyz, strict=True
    ):
        A.append(pose_to_matrix([*p, *abc]))
        Tb = np.eye(4)
        Tb[:3, :3] = quat_wxyz_to_rot(q)
        Tb[:3, 3] = tp
        B.append(Tb)
    pf = fit_base_tracker_and_tool_probe(A, B, min_spread_mm=min_spread_mm, source=data.source)
    rows = [
        f"  line {ln:4d}: {r:8.4f} mm {a:8.4f} deg"
        for ln, r, a in zip(data.line, pf.position_residuals_mm, pf.rotation_residuals_deg, strict=True)
    ]
    return {"T_base_tracker": pf.T_base_tracker, "T_tool_probe": pf.T_tool_probe}, rows, pf.rms_mm


def run(args: argparse.Namespace) -> int:
    if args.action == "capture":
        return capture.run(args)
    if args.action == "local":
        return local.run(args)
    if args.action == "stiffness":
        return stiffness.run(args)
    for name in ("pairs", "config"):
        if getattr(args, name) is None:
            raise CalibrationError(
                f"rtctl calibrate needs --{name} FILE (or: rtctl calibrate capture --out FILE)"
            )
    data = read_pairs_csv(args.pairs)
    if len(data.line) == 0:
        raise CalibrationError("no data rows", source=args.pairs)
    frames, rows, rms = _fit(data, args.min_spread_mm)
    print(f"{args.pairs}: {len(rows)} {'poses' if data.has_poses else 'points'}; residual per row:")
    print("\n".join(rows))
    print(f"RMS residual {rms:.4f} mm")
    poses = {k: matrix_to_pose(T) for k, T in frames.items()}
    for k, p in poses.items():
        print(f"{k} = {format_pose(p)}")
    if rms > args.max_rms_mm:
        raise CalibrationError(
            f"RMS residual {rms:.4f} mm exceeds --max-rms-mm {args.max_rms_mm}; config not written "
            "(check the rows with the largest residuals)",
            source=args.pairs,
        )
    if args.dry_run:
        print("dry run: config not written")
        return 0
    stamp = dt.datetime.now().astimezone().isoformat(timespec="seconds")
    by = f"rtctl calibrate {stamp}: {args.pairs}, {len(rows)} rows, rms {rms:.4f} mm"
    write_frames_section(args.config, {**poses, "calibrated_by": by}, comment=by)
    print(f"wrote [frames] {', '.join(poses)} to {args.config}")
    return 0
