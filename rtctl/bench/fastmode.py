"""The fast physics mode against the real-time cell: the same part error, cell by cell.

For each of ``--cells`` cells (seeds ``--seed``, ``--seed`` + 1, ...) on a ``--thickness-mm`` plate
(default 4): the planing pass, the snapshot "planed", its scan, the uncompensated 1 mm thesis cut
and its scan, measured as the demo measures (least-squares planes of the two scans,
rtctl.compensation.measure.analyse_cut), once in :class:`rtctl.sim.fastcell.FastCell` and once in
the real-time cell (``rtctl sim cell`` + ``rtctl run`` at the 4 ms RSI cycle, through
rtctl.demo.experiment.run_thickness with the "none" plan alone, at ``--feed-scale``, default the
quick demo's 12x).  Printed side by side: the two errors and their difference (goal, issue 28:
within 0.005 mm), FastCell's without its tracker-loop model (the loop's share), and FastCell's
noise-free face mean.

Both sides cut the same drawn cell (``rtctl sim cell --cell-seed``) with its cut-to-cut variability
switched off (``without("variability")``: its draws would differ between the sides); the
real-time cell's simulated tracker keeps its own noise, which FastCell does not draw.  Both measure
as the demo does, with the cell's honest scans seeded by the scan's name (the same scanner draws on
both sides, so their difference is the faces') registered on the raw band below the cut.

Run: ``rtctl bench fastmode [--cells 3] [--seed 0] [--feed-scale 12] [--fast-only] [--out DIR]``.
``--fast-only`` times FastCell alone (no processes).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rtctl.compensation.cutscan import path_raw_band_z_mm
from rtctl.compensation.fem import PlateGeometry
from rtctl.compensation.measure import analyse_cut
from rtctl.examples import TOOL_DIAMETER_MM, thesis_cut_path
from rtctl.sim.cells import build_part, draw_cell
from rtctl.sim.fastcell import FastCell
from rtctl.sim.part import PartModel

DOC_MM = 1.0
GOAL_MM = 0.005


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cells", type=int, default=3, help="cells compared (default 3)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first cell (default 0)")
    parser.add_argument("--thickness-mm", type=float, default=4.0, help="plate (default 4)")
    parser.add_argument("--feed-scale", type=float, default=12.0, help="both sides' feed scale (default 12)")
    parser.add_argument(
        "--cache-dir", type=Path, help="FE grid cache (default $RTCTL_CACHE or ~/.cache/rtctl)"
    )
    parser.add_argument("--out", type=Path, help="write fastmode.json here (and keep the runs' files)")
    parser.add_argument("--fast-only", action="store_true", help="FastCell alone, no real-time cell")


# ----- the cell: the one place that knows how a cell is drawn and handed to each side -----
def draw(seed: int) -> tuple[Any, Callable[..., PartModel]]:
    """The drawn cell ``seed`` with its cut-to-cut variability off (both sides alike), and the
    twin's part builder."""
    return draw_cell(seed).without("variability"), build_part


def realtime_config(seed: int, feed_scale: float, work: Path, cache_dir: Path | None) -> Any:
    """The demo harness's configuration for the real-time side of cell ``seed``: the same drawn
    cell (``--cell-seed``, variability off), the "none" plan alone, no open-loop pass; ``seed`` is
    also the cell's ``--seed`` (the raw face's waviness), as FastCell's."""
    from rtctl.demo.experiment import ExperimentConfig

    return ExperimentConfig(
        feed_scale=feed_scale,
        desired_doc_mm=DOC_MM,
        open_loop_pass=False,
        workdir=work,
        cache_dir=cache_dir,
        seed=seed,
        cell_seed=seed,
        cell_without=("variability",),
        strategies=("none",),
        progress=lambda m: print(f"      {m}", flush=True),
    )


def raw_band(t: float) -> tuple[float, float] | None:
    """The raw face below the cut, where the demo registers each milled scan (as a user would)."""
    return path_raw_band_z_mm(thesis_cut_path(DOC_MM), PlateGeometry(t), TOOL_DIAMETER_MM / 2)


# ----- the two sides -----
def fast_side(seed: int, t: float, k: float, cache_dir: Path | None, loop: bool = True) -> dict[str, float]:
    truth, build = draw(seed)
    fc = FastCell(truth, t, cache_dir=cache_dir, seed=seed, feed_scale=k, build_part=build, loop=loop)
    t0 = time.perf_counter()
    fc.reset()
    fc.planing_pass()
    t_plane = time.perf_counter() - t0
    fc.snapshot("planed")
    planed = fc.part.snapshot()
    t0 = time.perf_counter()
    fc.restore("planed")
    fc.run(thesis_cut_path(DOC_MM))
    t_cut = time.perf_counter() - t0
    # The demo's scan names, hence the scanner's very draws of the real-time side.
    m = analyse_cut(
        fc.scan(f"planed-{t:g}mm", surface="planed"),
        fc.scan(f"milled-{t:g}mm-none"),
        DOC_MM,
        raw_band_z_mm=raw_band(t),
    )
    z_cut = float(thesis_cut_path(DOC_MM).points_mm_deg[0, 2])
    face = fc.part.mean_depth_mm(z_cut)
    fc.part.restore(planed)
    planed_mean = fc.part.mean_depth_mm(z_cut)
    return {
        "error_mm": m.error_mm,
        "face_error_mm": DOC_MM - (face - planed_mean),  # the height maps' means, no scanner
        "planing_s": t_plane,
        "cut_s": t_cut,
        "steps": float(fc.steps),
    }


def realtime_side(seed: int, t: float, k: float, work: Path, cache_dir: Path | None) -> dict[str, Any]:
    from rtctl.demo.experiment import run_thickness

    r = run_thickness(t, realtime_config(seed, k, work, cache_dir))
    c = r.cut("none")
    return {
        "error_mm": c.error_mm,
        "tracking_rms_mm": c.tracking_rms_mm,
        "holds": r.holds,
        "late_redos": r.late_redos,
        "wall_s": r.wall_s,
    }


def run(args: argparse.Namespace) -> int:
    if args.cells < 1:
        raise SystemExit("--cells must be at least 1")
    t, k = float(args.thickness_mm), float(args.feed_scale)
    cache = args.cache_dir
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="rtctl-fastmode-") as tmp:
        base = args.out or Path(tmp)
        print(f"fast mode vs real-time cell: {t:g} mm plate, planed, 1 mm uncompensated cut, feed x{k:g}")
        print(
            f"{'cell':>5} {'fast':>9} {'real-time':>10} {'diff':>8} {'fast, no loop':>14} "
            f"{'fast face':>10} {'fast s':>7}"
        )
        for i in range(args.cells):
            seed = args.seed + i
            fast = fast_side(seed, t, k, cache)
            bare = fast_side(seed, t, k, cache, loop=False)
            row: dict[str, Any] = {"seed": seed, "fast": fast, "fast_no_loop": bare}
            rt_err = None
            if not args.fast_only:
                row["realtime"] = realtime_side(seed, t, k, base / f"cell-{seed}", cache)
                rt_err = row["realtime"]["error_mm"]
            diff = None if rt_err is None else fast["error_mm"] - rt_err
            row["difference_mm"] = diff
            rows.append(row)
            rt = "-" if rt_err is None else f"{rt_err:+.4f}"
            d = "-" if diff is None else f"{diff:+.4f}"
            print(
                f"{seed:>5} {fast['error_mm']:+9.4f} {rt:>10} {d:>8} {bare['error_mm']:+14.4f} "
                f"{fast['face_error_mm']:+10.4f} {fast['cut_s']:7.2f}",
                flush=True,
            )
        diffs = [abs(r["difference_mm"]) for r in rows if r["difference_mm"] is not None]
        if diffs:
            worst = max(diffs)
            verdict = "met" if worst <= GOAL_MM else "NOT met"
            print(f"largest |fast - real-time| {worst:.4f} mm (goal {GOAL_MM} mm: {verdict})")
        out = {"thickness_mm": t, "feed_scale": k, "variability": "off in both", "cells": rows}
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            f = args.out / "fastmode.json"
            tmp_f = f.with_suffix(".json.tmp")
            tmp_f.write_text(json.dumps(out, indent=1))
            tmp_f.replace(f)
            print(f"wrote {f}")
    return 0 if not diffs or max(diffs) <= GOAL_MM else 1
