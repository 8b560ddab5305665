"""``rtctl calibrate stiffness --loads FILE --config FILE``: the arm's joint stiffness from loads.

Reads the loads CSV (rtctl/robot/stiffness.py: joint angles, the load cell's force on the tool,
the tracker's tool displacement), fits the joint stiffness with the config's robot model as the
prior, prints each joint's figure and the residuals, and writes ``[robot]
joint_stiffness_nm_per_rad`` into the config (``--dry-run``: not).  The planner and ``rtctl
calibrate local apply --force-n`` take the arm's compliance from there.
"""

from __future__ import annotations

import argparse
import datetime as dt

import numpy as np

from rtctl.calibration import write_section
from rtctl.errors import CalibrationError
from rtctl.robot.model import THESIS_HOME_Q_DEG
from rtctl.robot.stiffness import fit_stiffness, read_loads_csv


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--loads", metavar="FILE", help="stiffness: the loads CSV")
    parser.add_argument(
        "--prior-sd",
        type=float,
        default=0.3,
        help="stiffness: the model's figures' relative sd (default 0.3)",
    )
    parser.add_argument(
        "--noise-mm",
        type=float,
        default=0.02,
        help="stiffness: a deflection's measurement sd, mm (default 0.02)",
    )


def run(args: argparse.Namespace) -> int:
    from rtctl.runtime.config import load_config
    from rtctl.runtime.robotsetup import robot_model

    for name in ("loads", "config"):
        if getattr(args, name) is None:
            raise CalibrationError(f"rtctl calibrate stiffness needs --{name} FILE")
    robot = robot_model(load_config(args.config).robot)
    if robot is None:
        raise CalibrationError(
            "the arm's stiffness needs a robot model (robot.model is 'none')", field="robot.model"
        )
    loads = read_loads_csv(args.loads)
    fit = fit_stiffness(robot, loads, args.prior_sd, args.noise_mm)
    print(f"{args.loads}: {len(loads.line)} loads")
    for j in range(6):
        k0, k, sd = fit.prior_nm_per_rad[j], fit.k_nm_per_rad[j], fit.rel_sd[j]
        print(
            f"  A{j + 1}: {k:12.4g} N·m/rad ({k / k0:.2f} of the model's {k0:.4g}; "
            f"compliance ±{100 * sd:.0f} %)"
        )
    print(
        f"deflections: the model's figures predict them to {fit.rms_prior_mm:.4f} mm RMS; the fit "
        f"{fit.rms_fit_mm:.4f} mm, held out (leave-one-load-out) {fit.rms_loo_mm:.4f} mm"
    )
    q_mid = np.asarray(THESIS_HOME_Q_DEG, float)
    c0 = robot.cartesian_compliance_mm_per_N(q_mid)
    c1 = fit.model(robot).cartesian_compliance_mm_per_N(q_mid)
    print(
        f"at the thesis cut's pose: C_yy {1000 * c0[1, 1]:.3f} µm/N as modelled, "
        f"{1000 * c1[1, 1]:.3f} identified"
    )
    if args.dry_run:
        print("dry run: config not written")
        return 0
    stamp = dt.datetime.now().astimezone().isoformat(timespec="seconds")
    values = ", ".join(f"{v:.5g}" for v in fit.k_nm_per_rad)
    why = f"rtctl calibrate stiffness {stamp}: {args.loads}, {len(loads.line)} loads"
    why += f", held out {fit.rms_loo_mm:.4f} mm"
    write_section(
        args.config,
        "robot",
        {"joint_stiffness_nm_per_rad": f"joint_stiffness_nm_per_rad = [{values}]  # {why}"},
    )
    print(f"wrote [robot] joint_stiffness_nm_per_rad to {args.config}")
    return 0
