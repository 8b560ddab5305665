"""Compensation across many drawn cells: ``rtctl bench robustness`` (issue 28).

A real cell differs from any model, so the planner's promise (plan offline, cut once, meet the
tolerance) is measured as a distribution over cells drawn from the committed ranges of
``sim/cells.toml``, each run through the user's protocol (``rtctl.bench.robustness_cell``) in the
twin's fast physics mode.  Cells are independent: they run in parallel on this machine's cores
(spawned processes: the FE solver's threads are not fork-safe) or, with ``--dask ADDRESS``, on an
existing Dask cluster.

Output: ``DIR/robustness.json`` with ``cells[]`` (seed, drawn truth, per thickness and plan:
``error_mm``, ``improvement_pct``, ``predicted_mm``, ``interval_mm``) and
``summary[plan][thickness_mm] = {median_improvement_pct, p10_improvement_pct, coverage, ...}``; and
``DIR/robustness.html`` with the distributions as plots.

Run: ``rtctl bench robustness --cells 20 --seed 1 --out DIR [--workers N] [--dask ADDRESS]
[--ideal GROUP ...]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.bench.robustness_cell import NO_TRACKER, PLANS, StudyConfig, run_cell
from rtctl.errors import InputError

JSON_NAME = "robustness.json"
HTML_NAME = "robustness.html"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cells", type=int, default=20, help="how many cells to draw (default 20)")
    p.add_argument("--seed", type=int, default=1, help="the first cell's seed; cell i is seed + i")
    p.add_argument("--out", type=Path, required=True, help="directory for robustness.json/.html")
    p.add_argument("--workers", type=int, help="local processes (default: the machine's cores)")
    p.add_argument("--dask", metavar="ADDRESS", help="run the cells on this Dask scheduler instead")
    p.add_argument("--cache-dir", type=Path, help="FE grid cache (default $RTCTL_CACHE or ~/.cache/rtctl)")
    p.add_argument(
        "--thickness-mm",
        type=float,
        nargs="+",
        default=[5.0, 4.0, 3.0],
        help="plates planned (default 5 4 3)",
    )
    p.add_argument(
        "--ideal",
        action="append",
        default=[],
        metavar="GROUP",
        help="switch a hidden-physics group of the twin off (repeatable): which part misses a goal",
    )
    p.add_argument(
        "--face",
        choices=("planing", "scan"),
        default="planing",
        help="the predictive plans' and the cell fit's face: the planing pass (its path and its measured "
        "spring-back; default) or the planed scan's plane (carries that scan's registration)",
    )


def seeds(first: int, n: int) -> list[int]:
    if n < 1:
        raise InputError("must be >= 1", field="--cells", value=n)
    return [first + i for i in range(n)]


def _local(cells: list[int], cfg: StudyConfig, workers: int) -> Iterator[dict[str, Any]]:
    if workers == 1:
        for s in cells:
            yield run_cell(s, cfg)
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = [pool.submit(run_cell, s, cfg) for s in cells]
        for f in as_completed(futures):
            yield f.result()


def _dask(cells: list[int], cfg: StudyConfig, address: str) -> Iterator[dict[str, Any]]:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError as exc:
        raise InputError("needs dask[distributed] (pip install 'dask[distributed]')", field="--dask") from exc
    with Client(address, timeout="20s") as client:
        futures = client.map(run_cell, cells, cfg=cfg, pure=False)
        for f in dask_completed(futures):
            yield f.result()


def run_study(
    cells: list[int],
    cfg: StudyConfig,
    *,
    workers: int = 1,
    dask_address: str | None = None,
    progress: Callable[[str], None] = lambda s: None,
) -> list[dict[str, Any]]:
    """Every cell's result, in seed order."""
    it = _dask(cells, cfg, dask_address) if dask_address else _local(cells, cfg, workers)
    out = []
    for r in it:
        out.append(r)
        progress(f"cell {r['seed']}: done in {r['wall_s']:.0f} s ({len(out)}/{len(cells)})")
    return sorted(out, key=lambda r: r["seed"])


def _rows(cells: Iterable[dict[str, Any]], plan: str, t: str) -> list[dict[str, Any]]:
    return [p for c in cells for p in c["thicknesses"].get(t, {}).get("plans", []) if p["plan"] == plan]


def summarize(cells: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    """``summary[plan][thickness_mm]``: median and P10 improvement over the cells that cut it,
    median error and median |error|, the intervals' coverage (share of cuts whose measured error
    fell inside the interval stated before the cut), and how many cells did not cut it."""
    thicknesses = sorted({t for c in cells for t in c["thicknesses"]}, key=float, reverse=True)
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for plan in PLANS:
        for t in thicknesses:
            rows = _rows(cells, plan, t)
            if not rows:
                continue
            imp = np.array([r["improvement_pct"] for r in rows if r["improvement_pct"] is not None], float)
            err = np.array([r["error_mm"] for r in rows if r["error_mm"] is not None], float)
            inside = [r["in_interval"] for r in rows if r["in_interval"] is not None]
            out.setdefault(plan, {})[t] = {
                "cells": len(rows),
                "not_cut": sum(r["error_mm"] is None for r in rows),
                "median_improvement_pct": float(np.median(imp)) if imp.size else None,
                "p10_improvement_pct": float(np.percentile(imp, 10)) if imp.size else None,
                "median_error_mm": float(np.median(err)) if err.size else None,
                "median_abs_error_mm": float(np.median(np.abs(err))) if err.size else None,
                "coverage": float(np.mean(inside)) if inside else None,
            }
            if plan == NO_TRACKER:
                out[plan][t] |= _beside_guided(cells, t)
    return out


def _beside_guided(cells: list[dict[str, Any]], t: str) -> dict[str, Any]:
    """The cut without the tracker against the same plan tracker-guided, cell by cell (issue 31's
    goal: within 0.02 mm): the median and the 90th percentile of |difference|, and the worst; and
    the same of two tracker-guided cuts of that path (the floor the cells' cut-to-cut variability
    and scans set)."""
    diff, again = [], []
    for c in cells:
        plate = c["thicknesses"].get(t, {})
        plans = {p["plan"]: p["error_mm"] for p in plate.get("plans", [])}
        free, guided = plans.get(NO_TRACKER), plans.get("predictive spatial + angle")
        if free is not None and guided is not None:
            diff.append(abs(free - guided))
        if plate.get("guided_again_error_mm") is not None and guided is not None:
            again.append(abs(plate["guided_again_error_mm"] - guided))
    out: dict[str, Any] = {}
    for name, v in (("diff_from_guided_mm", diff), ("diff_guided_again_mm", again)):
        if v:  # the second: the baseline, two tracker-guided cuts of the same path
            d = np.array(v)
            out |= {
                f"median_abs_{name}": float(np.median(d)),
                f"p90_abs_{name}": float(np.percentile(d, 90)),
                f"max_abs_{name}": float(d.max()),
            }
    return out


def write_json(file: Path, doc: dict[str, Any]) -> None:
    tmp = file.with_name(file.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1, default=float) + "\n", encoding="utf-8")
    tmp.replace(file)


def run(args: argparse.Namespace) -> int:
    from rtctl.bench.robustness_report import write_html
    from rtctl.plan_cache import default_cache_dir

    cells = seeds(args.seed, args.cells)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    cfg = StudyConfig(
        workdir=str((out / "cells").resolve()),
        cache_dir=str(args.cache_dir or default_cache_dir()),
        thicknesses_mm=tuple(args.thickness_mm),
        ideal=tuple(args.ideal),
        face=args.face,
    )
    workers = args.workers or min(len(cells), os.cpu_count() or 1)
    t0 = time.perf_counter()
    say = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    results = run_study(cells, cfg, workers=workers, dask_address=args.dask, progress=say)
    summary = summarize(results)
    doc = {
        "command": "rtctl bench robustness " + " ".join(sys.argv[3:]),
        "config": {**asdict(replace(cfg, workdir="cells")), "seeds": cells, "workers": workers},
        "wall_s": time.perf_counter() - t0,
        "summary": summary,
        "cells": results,
    }
    write_json(out / JSON_NAME, doc)
    html = write_html(doc, out / HTML_NAME)
    print(json.dumps({"summary": summary, "wall_s": doc["wall_s"], "html": str(html)}, indent=1))
    return 0
