"""``rtctl demo``: the thesis's experiment on the virtual cell (rtctl/demo/experiment.py does the work).

For each starting thickness (default 4 mm, ``--all`` for 6, 5, 4, 3): planing pass, non-compensated
cut, scan, data-driven plan from that scan, compensated cut, the thesis recipe's rigid and compliant
plans and the predictive spatial + angle plan (``--all-plans``, default with ``--all``: also
compliant + angle and predictive static), each cut and scanned.  Prints the table of the thesis's tables
4.7/4.8 from this run, and what an engineer checks on the loop: cycles, late replies and reply
latency as the robot measured them, and the tracking error with and without tracker feedback.
Plots (surface error maps, tracking error over the cut) and the JSON go to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from rtctl.demo.experiment import (
    DEMO_CELL_SEED,
    METHOD,
    NO_TRACKER,
    QUICK_STRATEGIES,
    STRATEGIES,
    ExperimentConfig,
    ThicknessResult,
    run_experiment,
    table,
)
from rtctl.demo.progress import ExperimentProgress
from rtctl.testing.procs import temp_workdir

QUICK_FEED_SCALE = 12.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--thickness-mm", type=float, nargs="+", default=[4.0], help="starting thickness(es)")
    p.add_argument("--all", action="store_true", help="the thesis's thicknesses 6, 5, 4, 3 mm")
    p.add_argument(
        "--feed-scale",
        type=float,
        default=1.0,
        help="move the tool this many times faster than programmed (forces stay those of "
        "the programmed feed; reported)",
    )
    p.add_argument("--quick", action="store_true", help=f"same as --feed-scale {QUICK_FEED_SCALE:g}")
    p.add_argument(
        "--all-plans",
        action="store_true",
        help="cut every plan (adds compliant + angle and predictive static; default with --all)",
    )
    p.add_argument(
        "--plans",
        nargs="+",
        choices=STRATEGIES,
        metavar="PLAN",
        help="cut these plans (and 'none', the reference, always): " + ", ".join(map(repr, STRATEGIES)),
    )
    p.add_argument("--no-open-loop", action="store_true", help="skip the open-loop air pass")
    p.add_argument(
        "--calibrate-on",
        type=float,
        metavar="MM",
        help="fit the cell's compliance from the uncompensated cut of a plate this thick (its own "
        "plate, cut first, when it is not one of the run's); default: the run's first plate",
    )
    p.add_argument(
        "--cell-seed",
        type=int,
        default=DEMO_CELL_SEED,
        help=f"the virtual cell, drawn from sim/cells.toml with this seed (default {DEMO_CELL_SEED}); "
        "rtctl bench robustness runs many",
    )
    p.add_argument(
        "--out", type=Path, default=Path("rtctl-demo"), help="plots, scans and JSON (default ./rtctl-demo)"
    )
    p.add_argument("--json", action="store_true", help="print the results as JSON (progress still on stderr)")


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_demo(args: argparse.Namespace) -> int:
    k = QUICK_FEED_SCALE if args.quick else float(args.feed_scale)
    thick = (6.0, 5.0, 4.0, 3.0) if args.all else tuple(args.thickness_mm)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    _progress(
        f"rtctl demo: {', '.join(f'{t:g}' for t in thick)} mm, RSI 4 ms, feed x{k:g}"
        + ("  (QUICK RUN: tool moved faster than programmed)" if k != 1 else "")
    )
    _progress(
        f"  the cell: drawn from sim/cells.toml with seed {args.cell_seed} (--cell-seed); the planner "
        "learns it from slotting tests and scans only"
    )
    plans: tuple[str, ...] = STRATEGIES if args.all or args.all_plans else QUICK_STRATEGIES
    if args.plans:
        plans = tuple(p for p in STRATEGIES if p == "none" or p in args.plans)
    _progress(f"  plans: {', '.join(plans)}" + ("" if plans == STRATEGIES else " (every plan: --all-plans)"))
    # Per plate: planing, one cut per strategy, the open-loop air pass (rtctl/demo/progress.py); and the
    # calibration plate's planing and uncompensated cut when it is not one of them.
    calibration_mm: float | None = args.calibrate_on
    if calibration_mm is not None and calibration_mm <= 0:
        raise SystemExit(f"rtctl demo: --calibrate-on must be a thickness in mm > 0 (got {calibration_mm:g})")
    passes = len(thick) * (1 + len(plans) + (0 if args.no_open_loop else 1))
    passes += 0 if calibration_mm is None or calibration_mm in thick else 2
    _progress(
        "  the predictive plans learn the cell from one uncompensated cut: "
        + (
            f"the {thick[0]:g} mm plate's"
            if calibration_mm is None or calibration_mm == thick[0]
            else f"the {calibration_mm:g} mm plate's"
            + ("" if calibration_mm in thick else " (a calibration plate, cut first)")
        )
    )
    with ExperimentProgress(passes) as shown, temp_workdir("rtctl-demo-") as tmp:
        cfg = ExperimentConfig(
            thicknesses_mm=thick,
            feed_scale=k,
            workdir=Path(tmp),
            progress=shown.message,
            on_status=shown.status,
            open_loop_pass=not args.no_open_loop,
            calibration_thickness_mm=calibration_mm,
            strategies=plans,
            cell_seed=args.cell_seed,
            cache_dir=out / "cache",
            scan_dir=(out / "scans").resolve(),
        )
        results = run_experiment(cfg)
    wall = time.monotonic() - t0
    summary = summarize(results, k, wall)
    summary["cell"] = {"seed": args.cell_seed, "truth": results[0].part.get("truth") if results else None}
    try:
        from rtctl.demo.plots import write_plots

        summary["plots"] = [str(f) for f in write_plots(results, out)]
    except ImportError as exc:  # matplotlib missing: the table is still the result
        summary["plots"] = [f"not written: {exc}"]
    from rtctl.demo.report import write_report

    summary["report"] = str(write_report(summary, out, " ".join(["rtctl", *sys.argv[1:]])))
    (out / "results.json").write_text(json.dumps(summary, indent=2))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_summary(summary)
    print(f"report (open in a browser): {summary['report']}", file=sys.stderr if args.json else sys.stdout)
    return 0


def summarize(results: list[ThicknessResult], feed_scale: float, wall_s: float) -> dict[str, Any]:
    tab = table(results, feed_scale)
    loop = []
    for r in results:
        lat = r.robot["latency_us"]
        closed = [c for c in r.cuts if c.strategy != NO_TRACKER]
        fb = [c.tracking_rms_mm for c in closed if c.tracking_rms_mm is not None]
        fbmax = [c.tracking_max_mm for c in closed if c.tracking_max_mm is not None]
        nt = next((c for c in r.cuts if c.strategy == NO_TRACKER and c.tracking_rms_mm is not None), None)
        loop.append(
            {
                "thickness_mm": r.thickness_mm,
                "cycles": r.robot["cycles"],
                "late_replies": r.robot["late_replies"],
                "rsi_stopped": r.robot["rsi_stopped"],
                "rsi_stops": r.robot["rsi_timeouts"],  # a pass it interrupts is redone
                "reply_latency_us": {k: round(v, 1) for k, v in lat.items() if k != "n"},
                "tracking_error_mm": {
                    "with_feedback": {"rms": max(fb) if fb else None, "max": max(fbmax) if fbmax else None},
                    "without_feedback": r.open_loop_tracking_mm,
                    # The cut without the tracker, the robot's error planned out: the twin's true
                    # tool against the intended path, normal to the feed.
                    "without_tracker_local_model": None
                    if nt is None
                    else {"rms": nt.tracking_rms_mm, "max": nt.tracking_max_mm},
                },
                "physics_step_us": r.part["step_us"],
                "max_cutting_force_n": r.part["max_force_n"],
                "holds_resumed": r.holds,
                "passes_redone_late": r.late_redos,  # the host starved the cell (experiment.py)
                "real_time_wait_s": round(r.real_time_wait_s, 1),  # ... and for how long, after it
                "wall_s": round(r.wall_s, 1),
            }
        )
    return {"feed_scale": feed_scale, "wall_s": round(wall_s, 1), "table": tab, "loop": loop}


def _f(v: float | None, fmt: str) -> str:
    """``v`` formatted, or a dash as wide as the format's field."""
    if v is not None:
        return format(v, fmt)
    width = "".join(ch for ch in fmt.split(".")[0] if ch.isdigit())
    return format("-", f">{width or 1}")


THESIS_ROWS = ("rigid", "compliant", "compliant + angle")


def _predicted(c: dict[str, Any]) -> str:
    """``+0.152 ±0.042`` (``T`` for a predictive plan's target, ``!`` when the cut fell outside)."""
    p, h = c.get("predicted_error_mm"), c.get("predicted_interval_mm")
    if p is None:
        return "-"
    mark = "T" if c.get("predicted_is_target") else ("!" if c.get("in_interval") is False else " ")
    return f"{p:+.3f}" + (f" ±{h:.3f}" if h is not None else "") + mark


def print_summary(s: dict[str, Any]) -> None:
    rows = s["table"]["rows"]
    print()
    print("Part error (mm, nominal - actual radial depth; > 0: wall left too thick) and improvement")
    print("over the non-compensated cut (%), as the thesis's tables 4.7/4.8, from this run's scans;")
    print("'predicted': the calibrated model's error for the path that was cut, ± its 90 % interval, stated")
    print("before the cut; for the predictive plans it is their target (T), not a prediction.")
    cell = s.get("cell") or {}
    if cell.get("seed") is not None:
        print(f"The cell: seed {cell['seed']} of sim/cells.toml's ranges (its truth: results.json, 'cell').")
    print(
        f"{'t (mm)':>6}  {'plan':<27} {'method':<16} {'programmed':>10} {'measured':>9} {'improv.':>8} "
        f"{'predicted ± 90 %':>17} {'tilt (deg)':>10}"
    )
    for r in rows:
        for n in STRATEGIES:
            c = r.get(n)
            if c is None:
                continue
            method = c.get("method") or METHOD.get(n, "")
            if c.get("programmed_doc_mm") is None:
                why = (c.get("note") or "")[:60]
                print(f"{r['thickness_mm']:>6g}  {n:<27} {method:<16} {'not compensable':>10}  {why}")
                continue
            tilt = c.get("tilt_deg")
            prog = f"{c['programmed_doc_mm']:.3f}" + (f"/{tilt:.2f}°" if tilt else "")
            imp = "-" if c.get("improvement_pct") is None else f"{c['improvement_pct']:.1f} %"
            print(
                f"{r['thickness_mm']:>6g}  {n:<27} {method:<16} {prog:>10} {_f(c.get('error_mm'), '+9.3f')} "
                f"{imp:>8} {_predicted(c):>17} "
                f"{_f(c.get('angle_between_planes_deg'), '10.3f')}"
            )
        if r.get("cell_fitted_here"):
            print(
                f"{'':>6}  (the cell was calibrated on this plate's uncompensated cut: "
                "its predictions here are in-sample)"
            )
    worse = [
        f"{r['thickness_mm']:g} mm {n}"
        for r in rows
        for n in STRATEGIES[1:]
        if (r.get(n, {}).get("improvement_pct") or 0.0) < 0.0
    ]
    if worse:
        thesis = all(w.split(" mm ", 1)[1] in THESIS_ROWS for w in worse)
        print(
            f"Worse than no compensation: {', '.join(worse)}."
            + (
                "  The thesis's model recipe keeps each column's largest deflection (§4.4.1), about 3x "
                "the face mean a scan measures, models the plate alone, and can over-compensate (§5.3); "
                "see docs/twin.md."
                if thesis
                else ""
            )
        )
    checked = [
        r[n]["in_interval"]
        for r in rows
        for n in STRATEGIES
        if n in r and not r[n].get("predicted_is_target") and r[n].get("in_interval") is not None
    ]
    if checked:
        print(
            f"Intervals: {sum(checked)} of {len(checked)} cuts the predictive model did not plan measured "
            "inside their 90 % interval (! marks the others)."
        )
    print("programmed: radial depth (mm) / tool tilt; tilt: angle between the planed and milled planes.")
    print()
    for lp in s["loop"]:
        lat = lp["reply_latency_us"]
        te = lp["tracking_error_mm"]
        fb, ol = te["with_feedback"], te["without_feedback"] or {}
        print(
            f"{lp['thickness_mm']:g} mm cell: cycles {lp['cycles']}, late replies {lp['late_replies']} "
            f"(RSI stops: {lp['rsi_stops']}), reply latency p50 {lat['p50']:.0f} µs "
            f"p99 {lat['p99']:.0f} µs p99.9 {lat['p99.9']:.0f} µs max {lat['max']:.0f} µs"
        )
        print(
            f"  tracking error in the cut: with feedback RMS {_f(fb['rms'], '.3f')} mm (worst cut) "
            f"max {_f(fb['max'], '.3f')} mm; without feedback RMS {_f(ol.get('rms'), '.3f')} mm "
            f"max {_f(ol.get('max'), '.3f')} mm (air pass)"
        )
        if te.get("without_tracker_local_model"):
            nt = te["without_tracker_local_model"]
            print(
                f"  without the tracker, the robot's error planned out: RMS {nt['rms']:.3f} mm max "
                f"{nt['max']:.3f} mm (the cut; the twin's true tool, normal to the feed)"
            )
        st = lp["physics_step_us"]
        print(
            f"  twin physics per cycle p50 {st['p50']:.0f} µs p99 {st['p99']:.0f} µs; "
            f"peak cutting force {lp['max_cutting_force_n']:.0f} N; tracker-stale holds resumed "
            f"{lp['holds_resumed']}; passes redone for late replies {lp['passes_redone_late']} "
            f"(then waited {lp['real_time_wait_s']:.0f} s for real time); {lp['wall_s']:.0f} s"
        )
    for p in s.get("plots", []):
        print(f"wrote {p}")
    print(f"total wall time {s['wall_s']:.0f} s")
    if s["feed_scale"] != 1.0:
        print(f"NOTE: feed raised x{s['feed_scale']:g} for a quick run (spindle sped up alike in the twin)")
