"""The arm's joint stiffness, identified from deflections measured under known loads.

The robot model's joint stiffness (``[robot] joint_stiffness_nm_per_rad``, the KR500 figures by
default) is a datasheet-style number; a real arm is usually softer.  At a few poses the spindle is
pressed against a load cell in several directions, the load cell reads the force F on the tool and
the tracker the tool's displacement d between unloaded and loaded.  With rigid links and joint
(gearbox) compliance, d = J K⁻¹ Jᵀ F: linear in the joint compliances.  Written as each joint's
compliance relative to the model's, s_j = k_model_j / k_j,

    d = Σ_j s_j · a_j,   a_j = J_j (J_jᵀ F) / k_model_j   (J_j: column j, linear rows in mm/rad),

a Bayesian least-squares fit with the model's figures as the prior (s_j ~ N(1, prior_sd²)) gives
each joint's stiffness and its uncertainty: joints the loads do not exercise stay at the prior
instead of taking a wild value from the noise.  The fit reports its residual and the
leave-one-load-out residual (each load predicted from a fit without it), and the prior's own
residual, so the operator sees what the identification bought.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rtctl.csvtable import read_table
from rtctl.errors import CalibrationError
from rtctl.robot.model import RobotModel

Vec = NDArray[np.float64]

JOINT_COLUMNS = tuple(f"robot_a{j}_deg" for j in range(1, 7))  # as in a pairs file
FORCE_COLUMNS = ("force_x_n", "force_y_n", "force_z_n")
DEFLECTION_COLUMNS = ("dx_mm", "dy_mm", "dz_mm")
COLUMNS = (*JOINT_COLUMNS, *FORCE_COLUMNS, *DEFLECTION_COLUMNS)
MIN_LOADS = 6  # one equation per axis per load; fewer than six loads barely constrain six joints


@dataclass(frozen=True)
class Loads:
    source: str
    line: list[int]
    q_deg: Vec  # (N, 6)
    force_n: Vec  # (N, 3) on the tool, base frame
    deflection_mm: Vec  # (N, 3) the tool's displacement, base frame


def read_loads_csv(path: str) -> Loads:
    """A header line naming the columns (``id`` optional, then COLUMNS in any order), one load per
    row; ``#`` lines and blanks skipped.  Every error names the file, line and field."""
    table = read_table(path, "the loads file", {*COLUMNS, "id"})
    table.require(COLUMNS)
    data, lines = table.numbers(COLUMNS), table.lines
    return Loads(path, lines, data[:, 0:6], data[:, 6:9], data[:, 9:12])


@dataclass(frozen=True)
class StiffnessFit:
    prior_nm_per_rad: Vec  # (6,)
    k_nm_per_rad: Vec  # (6,) the posterior's (its mean compliance, inverted)
    rel_sd: Vec  # (6,) the posterior sd of each joint's relative compliance s_j
    rms_prior_mm: float  # the model's figures predicting the loads
    rms_fit_mm: float
    rms_loo_mm: float  # leave-one-load-out

    def model(self, robot: RobotModel) -> RobotModel:
        """``robot`` with the identified stiffness."""
        out = robot.copy()
        out.joint_stiffness_Nm_per_rad = np.asarray(self.k_nm_per_rad, float)
        return out


def _design(robot: RobotModel, prior: Vec, q: Vec, f: Vec) -> Vec:
    """(3, 6): the displacement per unit relative compliance of each joint."""
    J = robot.jacobian(q, "tool")[:3, :] * 1000.0  # mm/rad
    tau_nmm = J.T @ f  # each joint's torque, N·mm
    return np.asarray(J * (tau_nmm / (prior * 1000.0)), float)


def fit_stiffness(
    robot: RobotModel, loads: Loads, prior_sd: float = 0.3, noise_mm: float = 0.02
) -> StiffnessFit:
    """The joint stiffness the loads say, with ``robot``'s own as the prior (module docstring)."""
    if robot.joint_stiffness_Nm_per_rad is None:
        raise CalibrationError(
            "the robot model has no joint stiffness to start from (robot.joint_stiffness_nm_per_rad)"
        )
    for name, v in (("prior_sd", prior_sd), ("noise_mm", noise_mm)):
        if not (math.isfinite(v) and v > 0):
            raise CalibrationError("must be a positive number", field=name, value=v)
    n = len(loads.line)
    if n < MIN_LOADS:
        raise CalibrationError(f"{n} loads are too few: at least {MIN_LOADS}", source=loads.source)
    small = np.linalg.norm(loads.force_n, axis=1) < 10.0
    if small.any():
        i = int(np.argmax(small))
        raise CalibrationError(
            "a load under 10 N deflects the arm by less than the tracker's noise",
            source=loads.source,
            line=loads.line[i],
            field="force_*_n",
        )
    prior = np.asarray(robot.joint_stiffness_Nm_per_rad, float)
    A = np.stack([_design(robot, prior, q, f) for q, f in zip(loads.q_deg, loads.force_n, strict=True)])
    y = loads.deflection_mm

    def solve(keep: NDArray[np.bool_]) -> tuple[Vec, Vec]:
        a, b = A[keep].reshape(-1, 6), y[keep].reshape(-1)
        precision = a.T @ a / noise_mm**2 + np.eye(6) / prior_sd**2
        cov = np.linalg.inv(precision)
        s = cov @ (a.T @ b / noise_mm**2 + np.ones(6) / prior_sd**2)
        return np.asarray(s, float), np.asarray(cov, float)

    everything = np.ones(n, bool)
    s, cov = solve(everything)
    if np.any(s <= 0.05):
        j = int(np.argmin(s))
        raise CalibrationError(
            f"joint A{j + 1} comes out {1 / max(s[j], 1e-9):.0f} times stiffer than the model: the loads "
            "do not fit a joint-compliance arm (check the force's sign: the force on the tool, base frame)",
            source=loads.source,
        )
    loo = []
    for i in range(n):
        keep = everything.copy()
        keep[i] = False
        si, _ = solve(keep)
        loo.append(A[i] @ si - y[i])

    def rms(r: ArrayLike) -> float:
        return float(np.sqrt(np.mean(np.sum(np.asarray(r) ** 2, axis=-1))))

    return StiffnessFit(
        prior_nm_per_rad=prior,
        k_nm_per_rad=prior / s,
        rel_sd=np.sqrt(np.diag(cov)),
        rms_prior_mm=rms(A.sum(axis=2) - y),
        rms_fit_mm=rms(np.einsum("nij,j->ni", A, s) - y),
        rms_loo_mm=rms(loo),
    )
