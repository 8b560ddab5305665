"""``rtctl sim load-cell``: the loads CSV a stiffness measurement gives on a drawn cell's arm.

On a cell: at a few poses the spindle is pressed against a load cell, in turn along ±X, ±Y and
±Z of the base; the load cell reads the force on the tool and the tracker the tool's displacement
from its unloaded position.  Here the twin's arm (sim/robot_world.py with the drawn cell's
[robot] truth: its own joint stiffness and play) is loaded with that force, and the readings get
the instruments' errors:

* the load cell: 0.5 % (1σ) gain error per axis and 0.5 N (1σ) per reading (assumption: a
  strain-gauge load cell of a few kN, ~0.1-0.5 % class);
* the tracker: the cell's drawn noise (variability.tracker_noise_mm) on each of the two samples
  the displacement is taken between.

It writes the columns ``rtctl calibrate stiffness --loads`` reads (rtctl/robot/stiffness.py).
"""

from __future__ import annotations

import argparse
import sys
import zlib
from pathlib import Path

import numpy as np

from rtctl.errors import RtctlError
from rtctl.sim.cells import CellTruth, arm

# The thesis cut's start, middle and end (the path's own box): the poses the cut is made in.
POSES_MM_DEG = (
    (1480.0, -11.7, 810.0, 0.0, 0.0, 180.0),
    (1525.0, -11.7, 810.0, 0.0, 0.0, 180.0),
    (1570.0, -11.7, 810.0, 0.0, 0.0, 180.0),
)
HEADER = (
    "id",
    *(f"robot_a{j}_deg" for j in range(1, 7)),
    "force_x_n",
    "force_y_n",
    "force_z_n",
    "dx_mm",
    "dy_mm",
    "dz_mm",
)


def measure(truth: CellTruth, force_n: float, seed: int, noise: bool = True) -> list[list[float]]:
    """One row per pose and direction: joints, the load cell's reading, the tracker's displacement."""
    from rtctl.sim.robot_world import ModelWorld

    world = ModelWorld(arm=arm(truth))
    rng = np.random.default_rng([seed, zlib.crc32(b"load-cell")])
    sd_tracker = truth["variability.tracker_noise_mm"] if noise else 0.0
    gain = 1.0 + (rng.normal(0.0, 0.005, 3) if noise else np.zeros(3))
    rows = []
    for pose in POSES_MM_DEG:
        for axis in range(3):
            for sign in (1.0, -1.0):
                world.ptp(pose)
                world.load(np.zeros(3))
                before = world.true_tool_pose()[:3] + rng.normal(0.0, sd_tracker, 3)
                f = np.zeros(3)
                f[axis] = sign * force_n
                world.load(f)
                after = world.true_tool_pose()[:3] + rng.normal(0.0, sd_tracker, 3)
                read = f * gain + (rng.normal(0.0, 0.5, 3) if noise else 0.0)
                rows.append([*world.q_act.tolist(), *read.tolist(), *(after - before).tolist()])
    return rows


def write_loads(
    truth: CellTruth, file: Path, force_n: float = 300.0, seed: int = 0, noise: bool = True
) -> Path:
    rows = measure(truth, force_n, seed, noise)
    lines = [
        f"# rtctl sim load-cell: the twin's cell seed {truth.seed}, {force_n:g} N along +-X, Y, Z at 3 poses"
    ]
    lines.append(",".join(HEADER))
    for k, r in enumerate(rows, start=1):
        lines.append(",".join([f"load{k}", *(f"{v:.6f}" for v in r)]))
    file.parent.mkdir(parents=True, exist_ok=True)
    tmp = file.with_name(file.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tmp.replace(file)
    return file


def main(argv: list[str] | None = None) -> int:
    from rtctl.sim.cut import add_cell_choice, cell_truth

    p = argparse.ArgumentParser(
        prog="rtctl sim load-cell",
        description="Write the loads CSV of a stiffness measurement (load cell, tracker) on a cell's arm.",
    )
    add_cell_choice(p)
    p.add_argument("--out", type=Path, required=True, help="the CSV to write")
    p.add_argument(
        "--force-n", type=float, default=300.0, help="the load along each direction (default 300 N)"
    )
    p.add_argument("--seed", type=int, default=0, help="the instruments' noise")
    p.add_argument("--no-noise", action="store_true", help="exact readings")
    args = p.parse_args(argv)
    if not (0.0 < args.force_n <= 5000.0):
        print(f"rtctl sim load-cell: --force-n must be in (0, 5000] N, got {args.force_n}", file=sys.stderr)
        return 2
    try:
        out = write_loads(cell_truth(args), args.out, args.force_n, args.seed, noise=not args.no_noise)
    except RtctlError as exc:
        print(f"rtctl sim load-cell: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0
