"""Cut physics of the virtual cell: the part the robot machines (see sim/part.py, docs/twin.md).

With ``--part-thickness-mm`` the cell carries a plate: every robot cycle (after the robot's own
step) the true tool pose goes into :class:`~rtctl.sim.part.PartModel`, which solves the wall's
deflection, cuts the height map and returns the cutting force; the force on the tool goes back
into the world (``ModelWorld.external_force_N``: the robot's joint compliance moves the true
tool, which the tracker sees and the daemon corrects).  Without a part nothing changes.

Control-port commands (JSON, sim/control.py):

* ``part`` ``{"action": "state" | "reset" | "snapshot" | "restore" | "clear_stats", "name": ...}``
* ``scan`` ``{"name": "milled-4mm", "surface": "current" | <snapshot name>, "seed": n}``: writes
  ``<scan-out>/<name>.csv`` (x,y,z mm, base frame) and returns its path: the cell's honest scan
  (sim/scan.py: the whole visible face, its noise, registration, outliers and lost edges).

Each cut (a ``reset`` or ``restore`` starts one) carries the cell's cut-to-cut variability
(sim/variability.py) as an offset of the cut the tracker does not see.
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)


def add_cell_choice(g: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--cell-seed`` / ``--cell-file`` and ``--cell-without``: which true cell (cell_truth)."""
    c = g.add_mutually_exclusive_group()
    c.add_argument(
        "--cell-seed",
        type=int,
        help="the true cell drawn from sim/cells.toml with this seed (default: the ranges' centre, "
        "the median cell)",
    )
    c.add_argument("--cell-file", type=Path, help="a saved draw (rtctl.sim.cells.save_truth)")
    g.add_argument(
        "--cell-without",
        action="append",
        default=[],
        metavar="GROUP",
        help="switch a group of the cell's physics to ideal (force, tool, runout, diameter, fixture, "
        "seating, holder, plate, scan, registration, variability, robot); repeatable",
    )


def add_cut_arguments(p: argparse.ArgumentParser) -> None:
    """Options of the simulated part (no part unless ``--part-thickness-mm`` is given)."""
    g = p.add_argument_group("simulated part (digital twin)")
    g.add_argument("--part-thickness-mm", type=float, help="carry a plate of this nominal thickness")
    add_cell_choice(g)
    g.add_argument(
        "--part-grid",
        type=Path,
        help="the twin's own wall compliance (.npz, rtctl.sim.twin_grid); "
        "default: built at start (~15-60 s per thickness) and cached in --part-cache-dir",
    )
    g.add_argument("--part-cache-dir", type=Path, help="grid cache (default $RTCTL_CACHE or ~/.cache/rtctl)")
    g.add_argument("--part-stock-mm", type=float, default=0.15, help="raw stock proud of the planed face")
    g.add_argument(
        "--part-time-scale",
        type=float,
        default=1.0,
        help="the daemon's feed scale: the spindle is sped up alike, so forces stay "
        "those of the programmed feed",
    )
    g.add_argument("--scan-out", type=Path, default=Path("scans"), help="where `scan` writes point clouds")


def cell_truth(args: argparse.Namespace) -> Any:
    """The cell's truth from ``--cell-seed`` / ``--cell-file`` (default: the centre cell)."""
    from rtctl.sim.cells import centre_cell, draw_cell, load_truth

    if getattr(args, "cell_file", None):
        truth = load_truth(args.cell_file)
    elif getattr(args, "cell_seed", None) is not None:
        truth = draw_cell(args.cell_seed)
    else:
        truth = centre_cell()
    without = getattr(args, "cell_without", None) or []
    return truth.without(*without) if without else truth


def _part_model(args: argparse.Namespace) -> Any:
    from rtctl.sim.cells import build_part
    from rtctl.sim.twin_grid import load_grid

    t0 = time.perf_counter()
    t = float(args.part_thickness_mm)
    truth = cell_truth(args)
    # The twin's own FE model of the wall, never the planner's (docs/twin.md).
    part = build_part(
        truth,
        t,
        cache_dir=args.part_cache_dir,
        time_scale=args.part_time_scale,
        seed=args.seed,
        stock_mm=args.part_stock_mm,
        grid=load_grid(args.part_grid) if args.part_grid else None,
    )
    log.info(
        "part: %g mm plate of cell seed %s, grid and force table ready in %.1f s",
        t,
        truth.seed,
        time.perf_counter() - t0,
    )
    return part, truth


def tool_z_axis(pose: np.ndarray) -> np.ndarray:
    """Third column of KUKA's R = Rz(A) Ry(B) Rx(C), written out: 2 µs instead of the 20 µs of a
    full pose matrix, in the 4 ms cycle.

    >>> from rtctl.geometry import pose_to_matrix
    >>> p = np.array([0, 0, 0, 12.0, -7.0, 171.0])
    >>> bool(np.allclose(tool_z_axis(p), pose_to_matrix(p)[:3, 2]))
    True
    """
    a, b, c = (math.radians(float(v)) for v in pose[3:6])
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return np.array([ca * sb * cc + sa * sc, sa * sb * cc - ca * sc, cb * cc])


def attach_cut_physics(robot: Any, world: Any, args: argparse.Namespace) -> dict[str, Any]:
    """Hook the part's physics into the robot cycle; returns extra control-port handlers."""
    if getattr(args, "part_thickness_mm", None) is None:
        return {}
    from rtctl.sim.scan import ScanErrors, scan_points, write_cloud
    from rtctl.sim.variability import CutVariability

    part, truth = _part_model(args)
    # Cut to cut, what the loop leaves and the tracker on the spindle housing cannot see (the
    # robot's residual, the spindle's growth); the tracker's own noise is the simulated AT960's.
    # Each reset or restore: a cut.
    var = CutVariability(truth, args.seed, plate_mm=float(args.part_thickness_mm), tracker_noise=False)
    scan_errors = ScanErrors.of(truth)
    snapshots: dict[str, np.ndarray] = {}
    model_world = hasattr(world, "external_force_N")
    if hasattr(world, "set_arm"):
        from rtctl.sim.cells import arm

        world.set_arm(arm(truth))  # the drawn cell's arm deflects under the cut
    # Simple world (no joint model): a Cartesian robot compliance, mm/N, of the KR500's order at
    # this pose (the model world gives ~0.3 mm under the thesis's 170 N).
    robot_c_mm_n = np.diag([1e-3, 2e-3, 1e-3])

    def on_cycle(dt_s: float) -> None:
        pose = world.true_tool_pose()
        # Tool Z points from the spindle to the tip (C = 180°: along −Z base); the axis "up" is −Z_tool.
        # The offset moves the cut, never the pose the tracker is shown (world.true_tool_pose).
        res = part.step(pose[:3] + var.tool_offset_mm(float(pose[0])), -tool_z_axis(pose), dt_s)
        f_tool = -res.force_part_n
        if model_world:
            world.external_force_N = f_tool
        else:
            d = world.deflection.copy()
            d[:3] = robot_c_mm_n @ f_tool
            world.deflection = d

    robot.on_cycle = on_cycle

    def state(req: dict[str, Any]) -> dict[str, Any]:
        action = str(req.get("action", "state"))
        name = str(req.get("name", "default"))
        if action == "reset":
            part.reset()
            var.start_cut()
        elif action == "snapshot":
            snapshots[name] = part.snapshot()
        elif action == "restore":
            if name not in snapshots:
                return {"error": f"no snapshot {name!r}; have {sorted(snapshots)}"}
            part.restore(snapshots[name])
            var.start_cut()
        elif action == "clear_stats":
            part.step_ns.clear()
            part.max_force_n = part.max_deflection_mm = part.max_residual_mm = 0.0
        elif action != "state":
            return {"error": f"unknown part action {action!r}"}
        return {
            "ok": True,
            "thickness_mm": part.spec.thickness_mm,
            # The drawn truth, for the run's report: the planner never reads it.
            "truth": truth.as_dict(),
            "plate": truth.plate(part.spec.thickness_mm),
            "time_scale": part.spec.time_scale,
            "force_part_n": part.force_part_n.tolist(),
            "deflection_mm": part.delta_mm.tolist(),
            "max_force_n": part.max_force_n,
            "max_deflection_mm": part.max_deflection_mm,
            "max_residual_mm": part.max_residual_mm,
            "step_us": part.timing_us(),
            "snapshots": sorted(snapshots),
        }

    def scan(req: dict[str, Any]) -> dict[str, Any]:
        surface = str(req.get("surface", "current"))
        face = part.snapshot() if surface == "current" else snapshots.get(surface)
        if face is None:
            return {"error": f"no surface {surface!r}; have current, {sorted(snapshots)}"}
        pts = scan_points(part, face, scan_errors, np.random.default_rng(int(req.get("seed", 0))))
        name = str(req.get("name", "scan"))
        out = write_cloud(
            pts,
            args.scan_out / f"{name}.csv",
            f"rtctl twin scan {name}: {part.spec.thickness_mm:g} mm plate, base frame mm",
        )
        return {"ok": True, "file": str(out.resolve()), "points": len(pts)}

    return {"part": state, "scan": scan}
