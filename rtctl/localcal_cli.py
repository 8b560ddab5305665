"""``rtctl calibrate local plan|capture|fit|apply``: a local calibration, to cut without the tracker.

In order, on a cell that has a tracker for the calibration (docs/local-calibration.md):

1. ``plan --path P --out plan.json --krl DIR``: N poses over the path's box, checked on the robot
   model, and the robot program that visits them (``rtctl_local.src``/``.dat``);
2. ``capture --plan plan.json --out pairs.csv``: with that program running and the daemon idle,
   one pair at each pose, in order (the frame calibration's capture, ``rtctl calibrate capture``);
3. ``fit --pairs pairs.csv --plan plan.json --config rtctl.toml --out local.json``: the error
   model, its residual and its held-out residual (rtctl/robot/localcal.py), through the calibrated
   ``[frames]`` of the config;
4. ``apply PATH --local local.json --out OUT``: the path with the predicted error taken out, as
   per-point offsets; the daemon then streams it with feedback off (``--dry-run``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.calibration import PairsData, read_pairs_csv
from rtctl.calibration_capture import append_row, existing_rows, row_values
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.robotplan import RobotKit, measured_force_scale
from rtctl.errors import CalibrationError
from rtctl.geometry import invert, pose_to_matrix, quat_wxyz_to_rot
from rtctl.path import ToolPath, load_path, save_path
from rtctl.pathio.krllocal import write_local_program
from rtctl.robot.localcal import (
    DEFAULT_MARGIN_MM,
    INSIDE_TOLERANCE_MM,
    Box,
    LocalModel,
    PosePlan,
    arm_deflection,
    fit_local,
    load_local,
    plan_poses,
    robot_compensated,
)
from rtctl.robot.model import THESIS_HOME_Q_DEG, RobotModel

PLAN_FORMAT = "rtctl-local-plan/1"
AT_POSE_MM = 1.0  # a captured pose this far from the plan's: the robot runs another program


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtctl calibrate local`` (with the frame calibration's own)."""
    parser.add_argument(
        "step", nargs="?", choices=("plan", "capture", "fit", "force", "apply"), help="local: the step"
    )
    parser.add_argument(
        "file", nargs="?", help="apply: the path file to compensate; force: the calibration cut's recording"
    )
    parser.add_argument("--path", help="plan: the path to calibrate around (rtctl-path/1, base frame)")
    parser.add_argument("--poses", type=int, default=30, help="plan: how many poses (default 30)")
    parser.add_argument(
        "--margin-mm",
        type=float,
        default=DEFAULT_MARGIN_MM,
        help="plan: the box around the path (default 10)",
    )
    parser.add_argument("--krl", type=Path, metavar="DIR", help="plan: write rtctl_local.src/.dat here")
    parser.add_argument("--plan", type=Path, metavar="FILE", help="capture, fit: the plan (plan --out)")
    parser.add_argument("--local", type=Path, metavar="FILE", help="apply: the local model (fit --out)")
    parser.add_argument(
        "--allow-extrapolation", action="store_true", help="apply: warn, not refuse, outside the volume"
    )
    parser.add_argument(
        "--force-n",
        type=float,
        nargs=3,
        metavar=("FX", "FY", "FZ"),
        help="apply: the cut's force on the tool (N, base frame); the arm's deflection under it, with "
        "the config's [robot] stiffness (rtctl calibrate stiffness), is taken out too",
    )
    parser.add_argument(
        "--cut-force",
        action="store_true",
        help="apply: the arm's deflection under the planner's force along the path (the thesis "
        "cut's conditions: 1 mm radial, 35 mm axial, 82 mm/min at 1000 rpm, the feed along +X), "
        "with --coefficients, --plate-x-mm, --config and the measured --force-scale",
    )
    parser.add_argument(
        "--coefficients", type=Path, metavar="FILE", help="force, apply: the cell's (rtctl plan calibrate)"
    )
    parser.add_argument(
        "--plate-x-mm", type=float, nargs=2, metavar=("X0", "X1"), help="force, apply: the plate's ends"
    )
    parser.add_argument(
        "--removed-mm", type=float, help="force: the radial depth the calibration cut removed (its scan)"
    )
    parser.add_argument(
        "--force-scale",
        type=float,
        nargs=3,
        metavar=("SX", "SY", "SZ"),
        help="apply: the cut's force over the force model's, per axis, as `force` measured it",
    )
    parser.add_argument(
        "--pose-timeout-s",
        type=float,
        default=60.0,
        help="capture: wait this long for each pose (default 60)",
    )


def run(args: argparse.Namespace) -> int:
    steps = {"plan": _plan, "capture": _capture, "fit": _fit, "force": _force, "apply": _apply}
    if args.step is None:
        raise CalibrationError("rtctl calibrate local needs a step: plan, capture, fit, force or apply")
    return steps[args.step](args)


def _need(args: argparse.Namespace, *names: str) -> None:
    for name in names:
        if getattr(args, name) is None:
            raise CalibrationError(f"rtctl calibrate local {args.step} needs --{name.replace('_', '-')}")


# ----- plan -----


def _plan(args: argparse.Namespace) -> int:
    from rtctl.runtime.config import load_config
    from rtctl.runtime.robotsetup import robot_model

    _need(args, "path", "out")
    path = _base_path(args.path)
    cfg = load_config(args.config)
    robot = robot_model(cfg.robot)
    if robot is None:
        raise CalibrationError("a pose plan needs a robot model (robot.model is 'none')", field="robot.model")
    plan = plan_poses(robot, path.commanded_mm_deg, args.poses, THESIS_HOME_Q_DEG, args.margin_mm)
    _save_plan(args.out, plan, str(args.path))
    lo, hi = plan.box.lo_mm, plan.box.hi_mm
    box = ", ".join(f"{a} {lo[k]:.1f}..{hi[k]:.1f}" for k, a in enumerate("xyz"))
    print(
        f"{args.out}: {len(plan.poses_mm_deg)} poses in {box} mm; each reachable, inside the joint "
        "limits, away from singularities"
    )
    if args.krl is not None:
        for f in write_local_program(args.krl, plan.poses_mm_deg, plan.q_deg):
            print(f"wrote {f}")
    return 0


def _base_path(file: str) -> ToolPath:
    path = load_path(file)
    if path.frame != "base":
        raise CalibrationError(
            "the local calibration works in the robot's base frame; this path is in the part frame "
            "(export it in the base frame first)",
            source=file,
            field="frame",
            value=path.frame,
        )
    return path


def _save_plan(out: Path, plan: PosePlan, source: str) -> None:
    data = {
        "format": PLAN_FORMAT,
        "path": source,
        "box_lo_mm": plan.box.lo_mm.tolist(),
        "box_hi_mm": plan.box.hi_mm.tolist(),
        "poses_mm_deg": np.round(plan.poses_mm_deg, 4).tolist(),
        "joints_deg": np.round(plan.q_deg, 4).tolist(),
    }
    out.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")


def load_plan(file: Path) -> tuple[Box, np.ndarray]:
    """The plan's box and poses (N, 6); every problem names the file."""
    src = str(file)
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CalibrationError(f"cannot read the plan: {exc.strerror}", source=src) from exc
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"not a JSON file: {exc}", source=src) from exc
    if not isinstance(data, dict) or data.get("format") != PLAN_FORMAT:
        raise CalibrationError(
            f"not a {PLAN_FORMAT} file (rtctl calibrate local plan)", source=src, field="format"
        )
    try:
        lo, hi = np.asarray(data["box_lo_mm"], float), np.asarray(data["box_hi_mm"], float)
        poses = np.asarray(data["poses_mm_deg"], float)
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"missing or not numbers: {exc}", source=src) from None
    if lo.shape != (3,) or hi.shape != (3,) or poses.ndim != 2 or poses.shape[1] != 6:
        raise CalibrationError("box_lo_mm, box_hi_mm: 3 numbers; poses_mm_deg: rows of 6", source=src)
    if not (np.all(np.isfinite(poses)) and np.all(hi > lo)):
        raise CalibrationError("the box is empty or a pose is not finite", source=src)
    return Box(lo, hi), poses


# ----- capture -----


def _capture(args: argparse.Namespace) -> int:
    from rtctl.api import DaemonUnreachable, call_first, client_socket_paths

    _need(args, "plan", "out")
    _box, poses = load_plan(args.plan)
    done = len(existing_rows(args.out))  # a capture interrupted goes on where it stopped
    paths = (args.socket,) if args.socket else client_socket_paths()
    for k in range(done, len(poses)):
        deadline = time.monotonic() + args.pose_timeout_s
        while True:
            try:
                _p, reply = asyncio.run(call_first(paths, "pair", stay=False))
            except (DaemonUnreachable, OSError, TimeoutError) as exc:
                print(f"rtctl: the daemon did not answer: {exc}", file=sys.stderr)
                return 1
            if reply.get("ok"):
                break
            why = str(reply.get("error"))
            if _final(why) or time.monotonic() > deadline:
                print(f"rtctl: pose {k + 1} of {len(poses)}: {why}", file=sys.stderr)
                return 1
            time.sleep(0.2)  # the robot is on its way to the pose, or settling
        pair: dict[str, Any] = reply["pair"]
        off_mm = float(np.linalg.norm(np.asarray(pair["robot_mm"]) - poses[k, :3]))
        if off_mm > AT_POSE_MM:
            print(
                f"rtctl: pose {k + 1}: the robot stood {off_mm:.1f} mm from the plan's pose, not "
                f"captured: is the plan's program (rtctl_local.src) the one running?",
                file=sys.stderr,
            )
            return 1
        n = append_row(args.out, f"local{k + 1}", row_values(pair))
        print(f"{args.out}: row {n} of {len(poses)}", flush=True)
    return 0


def _final(why: str) -> bool:
    """A refusal that waiting does not end (the daemon armed, a SEND list without RIst, ...)."""
    return any(s in why for s in ("capture only while idle", "carry no", "with_stop is off"))


# ----- fit -----


def measured_tool_mm(data: PairsData, T_base_tracker: np.ndarray, T_tool_probe: np.ndarray) -> np.ndarray:
    """(N, 3) where the tracker saw the tool, in the base frame, through the calibrated frames."""
    if data.tracker_quat_wxyz is None:  # a reflector at the TCP
        return np.asarray((T_base_tracker[:3, :3] @ data.tracker_mm.T).T + T_base_tracker[:3, 3], float)
    out = np.empty((len(data.line), 3))
    T_probe_tool = invert(T_tool_probe)
    for i, (p, q) in enumerate(zip(data.tracker_mm, data.tracker_quat_wxyz, strict=True)):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = quat_wxyz_to_rot(q), p
        out[i] = (T_base_tracker @ T @ T_probe_tool)[:3, 3]
    return out


def _fit(args: argparse.Namespace) -> int:
    from rtctl.runtime.config import load_config

    _need(args, "pairs", "plan", "config", "out")
    cfg = load_config(args.config)
    if not cfg.frames.calibrated_by:
        raise CalibrationError(
            "the [frames] are the uncalibrated defaults: calibrate the frames first (rtctl calibrate "
            "--pairs), the local model is measured through them",
            source=str(args.config),
            field="frames.calibrated_by",
        )
    box, _poses = load_plan(args.plan)
    data = read_pairs_csv(args.pairs)
    measured = measured_tool_mm(
        data, pose_to_matrix(cfg.frames.T_base_tracker), pose_to_matrix(cfg.frames.T_tool_probe)
    )
    model = fit_local(data.robot_mm, measured, box, source=args.pairs)
    err = np.linalg.norm(measured - data.robot_mm, axis=1)
    args.out.write_text(json.dumps(model.to_json(), indent=1) + "\n", encoding="utf-8")
    print(
        f"{args.pairs}: {model.n_poses} poses; the robot's error there {np.sqrt(np.mean(err**2)):.4f} mm RMS "
        f"(max {err.max():.4f}); the local model's residual {model.rms_fit_mm:.4f} mm RMS, held out "
        f"(leave-one-out) {model.rms_loo_mm:.4f} mm RMS, max {model.max_loo_mm:.4f} mm"
    )
    print(f"wrote {args.out}")
    return 0


# ----- apply -----


def _kit(args: argparse.Namespace, option: str, scale: tuple[float, float, float] | None = None) -> RobotKit:
    """The local model and the config's robot model with its stiffness, for the cut's force."""
    _need(args, "local", "config", "coefficients", "plate_x_mm")
    return RobotKit(args.local, load_local(args.local), _robot(args, option), args.config, {}, scale)


def _force(args: argparse.Namespace) -> int:
    from rtctl.compensation.coefficients import load_coefficients

    _need(args, "file", "removed_mm")
    kit = _kit(args, "calibrate local force")
    scale, info = measured_force_scale(
        kit,
        Path(args.file),
        PlanInputs(),
        load_coefficients(args.coefficients),
        args.removed_mm,
        tuple(args.plate_x_mm),
    )
    print(
        f"{args.file}: the arm deflected {info['measured_deflection_mm']} mm over {info['cycles']} "
        f"cycles of the cut: {info['measured_force_n']} N on the tool; the force model's at "
        f"{args.removed_mm:g} mm, {info['model_force_n']} N"
    )
    print("apply it with: --force-scale " + " ".join(f"{v:.3f}" for v in scale))
    return 0


def _apply(args: argparse.Namespace) -> int:
    from rtctl.compensation.coefficients import load_coefficients

    _need(args, "file", "local", "out")
    if args.cut_force and args.force_n is not None:
        raise CalibrationError("--cut-force or --force-n, not both: each is the cut's force")
    path = _base_path(args.file)
    model: LocalModel = load_local(args.local)
    if args.cut_force:
        scale = None if args.force_scale is None else tuple(args.force_scale)
        if scale is None:
            print(
                "rtctl: warning: no --force-scale: the force model's own force, not the one the "
                "calibration cut measured (rtctl calibrate local force)",
                file=sys.stderr,
            )
        out, offsets = _kit(args, "--cut-force", scale).compensate(
            path,
            PlanInputs(),
            load_coefficients(args.coefficients),
            plate_x_mm=tuple(args.plate_x_mm),
            allow_extrapolation=args.allow_extrapolation,
            out_name=str(args.out),
        )
    else:
        out, offsets = robot_compensated(
            path,
            model,
            str(args.local),
            deflection_mm=None if args.force_n is None else _deflection(args),
            force_note=None if args.force_n is None else [float(v) for v in args.force_n],
            allow_extrapolation=args.allow_extrapolation,
            out_name=str(args.out),
        )
    outside_mm = model.box.outside_mm(path.commanded_mm_deg[:, :3])
    n_outside = int(np.sum(outside_mm > INSIDE_TOLERANCE_MM))
    if n_outside:
        print(
            f"rtctl: warning: {n_outside} points outside the calibrated volume "
            f"(up to {outside_mm.max():.1f} mm): their offsets are extrapolated",
            file=sys.stderr,
        )
    save_path(out, args.out)
    size = np.linalg.norm(offsets[:, :3], axis=1)
    print(
        f"{args.out}: {len(offsets)} points, the robot's predicted error taken out "
        f"({size.mean():.4f} mm mean, {size.max():.4f} mm max)"
    )
    return 0


def _robot(args: argparse.Namespace, option: str) -> RobotModel:
    """The config's robot model, with its stiffness (identified, or warned that it is not)."""
    from rtctl.runtime.config import load_config
    from rtctl.runtime.robotsetup import robot_model

    if args.config is None:
        raise CalibrationError(f"{option} needs --config: the arm's stiffness is the config's [robot]")
    cfg = load_config(args.config)
    robot = robot_model(cfg.robot)
    if robot is None or robot.joint_stiffness_Nm_per_rad is None:
        raise CalibrationError(f"{option} needs a robot model with joint stiffness", field="robot.model")
    if not cfg.robot.joint_stiffness_nm_per_rad:
        print(
            "rtctl: warning: [robot] joint_stiffness_nm_per_rad is the model's default, not identified "
            "(rtctl calibrate stiffness): the deflection taken out is the model's",
            file=sys.stderr,
        )
    return robot


def _deflection(args: argparse.Namespace) -> Callable[[np.ndarray], np.ndarray]:
    """The arm's deflection under ``--force-n`` at poses (N, 6), with the config's robot model."""
    return arm_deflection(_robot(args, "--force-n"), args.force_n)
