"""``rtctl plan``: the offline planner's command line.

::

    rtctl plan data-driven --error-mm 0.22 [--nominal-doc-mm 1] --path IN --out-path OUT
    rtctl plan model --thickness-mm 4 [--cell CELL] [--planed P.csv] [--angle] [--spatial] --path IN ...
    rtctl plan model --recipe thesis --thickness-mm 4 --model compliant [--angle] [--spatial] --plots DIR
    rtctl plan model --recipe thesis --thickness-mm 3 4 5 6 --plots DIR   (a table and the per-thickness plot)
    rtctl plan calibrate-cell --planed A.csv --milled B.csv --thickness-mm 6 --path CUT --out CELL
    rtctl plan measure --planed A.csv --milled B.csv [--nominal-doc-mm 1]
    rtctl plan calibrate --forces slots.csv --flutes 2 --axial-depth-mm 1.27 [--out COEFFS.toml]
    (plan model and calibrate-cell take --coefficients COEFFS.toml instead of the --material set's)

Every handler returns an exit code; bad input raises an :class:`~rtctl.errors.RtctlError`, which
``rtctl.cli.main`` prints as one line and turns into exit code 2.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.compensation.cli_predictive import add_calibrate_cell, add_cell_arguments
from rtctl.compensation.clouds import add_cloud_options
from rtctl.compensation.fem import MeshSpec, PlateGeometry
from rtctl.compensation.models import geometric_series_doc_mm
from rtctl.compensation.planner import PlanInputs, PlanResult, plan_model
from rtctl.compensation.tooling import CutConditions, EndMill, runout_from_dial
from rtctl.errors import InputError


def _common_out(p: argparse.ArgumentParser) -> None:
    p.add_argument("--path", type=Path, help="nominal path file to compensate")
    p.add_argument("--out-path", type=Path, help="write the compensated path here (needs --path)")
    p.add_argument("--report", type=Path, help="write a JSON report here")
    p.add_argument("--desired-doc-mm", type=float, default=1.0, help="radial depth wanted (default 1)")


def _part_options(m: argparse.ArgumentParser) -> None:
    """The plate, tool, cut and FE options every model-based action shares."""
    m.add_argument("--material", default="6061-T6", help="6061-T6 (default) or 6061-T6-thesis")
    m.add_argument(
        "--coefficients",
        type=Path,
        help="cutting coefficients from 'rtctl plan calibrate --out' (rtctl-coefficients/1) instead "
        "of the --material set's; the elastic constants stay the material's",
    )
    m.add_argument("--feed-mm-min", type=float, default=82.0)
    m.add_argument("--rpm", type=float, default=1000.0)
    m.add_argument("--axial-depth-mm", type=float, default=35.0)
    m.add_argument("--mode", choices=("climb", "up"), default="climb")
    m.add_argument("--diameter-mm", type=float, default=25.4)
    m.add_argument("--flutes", type=int, default=4)
    m.add_argument("--helix-deg", type=float, default=30.0)
    m.add_argument("--runout-mm", type=float, default=0.0, help="the tool axis's offset from the spindle's")
    m.add_argument("--runout-phase-deg", type=float, default=0.0, help="of that offset, from flute 0")
    m.add_argument(
        "--dial-mm",
        type=float,
        nargs="+",
        metavar="MM",
        help="a dial test indicator's reading on each flute's tip (flute 0, then each next flute ahead "
        "in the cut; `rtctl sim dial` gives a drawn cell's): the runout and its phase from them",
    )
    m.add_argument("--plate-width-mm", type=float, default=50.0)
    m.add_argument("--plate-height-mm", type=float, default=45.0, help="free height above the vise")
    m.add_argument("--base-height-mm", type=float, default=5.0)
    m.add_argument("--base-thickness-mm", type=float, default=6.35)
    m.add_argument("--mesh-size-mm", type=float, default=2.5)
    m.add_argument("--layers", type=int, default=1)
    m.add_argument("--exclude-exit-columns", type=int, default=2)
    m.add_argument(
        "--robot-compliance-mm-n",
        type=float,
        nargs=9,
        metavar="C",
        help="robot Cartesian compliance, 3x3 row-major, mm/N, base frame (default zeros)",
    )
    m.add_argument(
        "--plate-start-x-mm",
        type=float,
        help="base X of the plate's entry edge (spatial offsets); default from the path's "
        "provenance 'plate_x_mm' or 'plate' ('x A..B'), else its first point",
    )


def add_subcommands(subparsers: Any) -> None:
    plan = subparsers.add_parser("plan", help="offline compensation planner (thesis ch. 3-4)")
    psub = plan.add_subparsers(dest="plan_action", required=True)

    d = psub.add_parser("data-driven", help="DOC/(1-eps) from a measured error")
    g = d.add_mutually_exclusive_group(required=True)
    g.add_argument("--error-mm", type=float, help="measured wall-thickness error of an uncompensated cut")
    g.add_argument("--error-fraction", type=float, help="eps directly (0.22 = 22 %%)")
    d.add_argument("--nominal-doc-mm", type=float, default=1.0, help="depth programmed in that cut")
    _common_out(d)
    d.set_defaults(fn=_data_driven)

    m = psub.add_parser(
        "model", help="force model + FE plate model: predictive plans (default) or the thesis's recipe"
    )
    m.add_argument("--thickness-mm", type=float, nargs="+", required=True, help="starting wall thickness")
    m.add_argument(
        "--model", choices=("rigid", "compliant"), default="compliant", help="the thesis recipe's model"
    )
    m.add_argument("--angle", action="store_true", help="also compensate the surface angle (tool tilt)")
    m.add_argument(
        "--spatial",
        action="store_true",
        help="offsets varying along the feed with tilt (past the thesis) instead of one static",
    )
    _part_options(m)
    add_cell_arguments(m)
    m.add_argument("--plots", type=Path, help="write PNG plots into this directory")
    _common_out(m)
    m.set_defaults(fn=_model)

    s = psub.add_parser("measure", help="planed + milled point clouds -> actual depth, error, eps")
    s.add_argument("--planed", type=Path, required=True)
    s.add_argument("--milled", type=Path, required=True)
    s.add_argument("--nominal-doc-mm", type=float, default=1.0, help="depth programmed for that cut")
    s.add_argument(
        "--raw-band-z-mm",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="heights (the scans' z) of the raw face below the cut that both scans see: the milled scan "
        "is registered onto the planed one there (offset along the normal, tilt) and only its points "
        "above the band measure the cut",
    )
    _common_out(s)
    add_cloud_options(s)
    s.set_defaults(fn=_measure)

    cc = add_calibrate_cell(psub, _part_options, _common_out)
    add_cloud_options(cc)
    cc.set_defaults(fn=_calibrate_cell, model="compliant")

    c = psub.add_parser("calibrate", help="cutting coefficients from slotting tests (eq. 4.1)")
    c.add_argument("--forces", type=Path, required=True, help="CSV feed_per_tooth_mm,fx_n,fy_n,fz_n")
    c.add_argument("--flutes", type=int, required=True)
    c.add_argument("--axial-depth-mm", type=float, required=True)
    c.add_argument("--out", type=Path, help="write the coefficients file here (rtctl-coefficients/1)")
    c.add_argument("--report", type=Path)
    c.set_defaults(fn=_calibrate)


def _write_path(args: argparse.Namespace, provenance: dict[str, object], **offsets: Any) -> None:
    if args.out_path is None:
        return
    if args.path is None:
        raise InputError(
            "--out-path needs --path (the nominal path to compensate)", source="<cli>", field="--path"
        )
    from rtctl.compensation.pathout import compensated_path
    from rtctl.path import load_path, save_path

    out = compensated_path(load_path(args.path), provenance=provenance, **offsets)
    save_path(out, args.out_path)
    print(f"wrote {args.out_path}")


def _series_report(kind: str, eps: float, args: argparse.Namespace, extra: dict[str, Any]) -> int:
    doc = geometric_series_doc_mm(args.desired_doc_mm, eps)
    print(
        f"error fraction {eps:.4f}  ->  programmed radial depth {doc:.4f} mm "
        f"(+{doc - args.desired_doc_mm:.4f} mm in +Y)"
    )
    prov = {
        "model": kind,
        "error_fraction": eps,
        "desired_doc_mm": args.desired_doc_mm,
        "compensated_doc_mm": doc,
        **extra,
    }
    _write_path(args, prov, static_y_mm=doc - args.desired_doc_mm)
    if args.report:
        from rtctl.compensation.report import write_json

        write_json({"kind": kind, **prov}, args.report)
    return 0


def _data_driven(args: argparse.Namespace) -> int:
    if args.error_fraction is not None:
        eps = float(args.error_fraction)
    else:
        if not args.nominal_doc_mm > 0:
            raise InputError(
                "must be > 0", source="<cli>", field="--nominal-doc-mm", value=args.nominal_doc_mm
            )
        eps = args.error_mm / args.nominal_doc_mm
    return _series_report("data-driven", eps, args, {"error_mm": args.error_mm})


def _measure(args: argparse.Namespace) -> int:
    from rtctl.compensation.clouds import cloud_from_args
    from rtctl.compensation.measure import analyse_cut

    band = (float(args.raw_band_z_mm[0]), float(args.raw_band_z_mm[1])) if args.raw_band_z_mm else None
    meas = analyse_cut(
        cloud_from_args(args, args.planed),
        cloud_from_args(args, args.milled),
        args.nominal_doc_mm,
        (str(args.planed), str(args.milled)),
        raw_band_z_mm=band,
    )
    print(
        f"planed plane RMS {meas.planed.rms_residual_mm:.4f} mm ({meas.planed.n_points} points, "
        f"{meas.planed.n_rejected} outliers rejected), milled {meas.milled.rms_residual_mm:.4f} mm "
        f"({meas.milled.n_points} points, {meas.milled.n_rejected} outliers rejected)"
    )
    reg = meas.registration
    if reg.method == "none":
        print(f"registration: none ({reg.reason})")
    else:
        print(
            f"registration on the raw band ({reg.n_points} points): milled scan offset "
            f"{reg.offset_mm:+.4f} mm along the normal, tilt {reg.tilt_z_deg:+.4f} deg (height) "
            f"{reg.tilt_x_deg:+.4f} deg (feed), removed"
        )
    print(
        f"actual radial depth {meas.actual_doc_mm:.4f} mm, error {meas.error_mm:+.4f} mm, "
        f"angle between planes {meas.angle_between_deg:.3f} deg"
    )
    return _series_report("measured", meas.error_fraction, args, {"measurement": meas.as_dict()})


def _calibrate(args: argparse.Namespace) -> int:
    from rtctl.compensation.calibration import calibrate, load_mean_forces

    feeds, forces = load_mean_forces(args.forces)
    cal = calibrate(
        feeds, forces, flutes=args.flutes, axial_depth_mm=args.axial_depth_mm, source=str(args.forces)
    )
    k = cal.coefficients
    print(
        f"Ktc {k.ktc_n_mm2:.1f} Krc {k.krc_n_mm2:.1f} Kac {k.kac_n_mm2:.1f} N/mm^2, "
        f"Kte {k.kte_n_mm:.2f} Kre {k.kre_n_mm:.2f} Kae {k.kae_n_mm:.2f} N/mm"
    )
    for axis, f in cal.fits.items():
        print(f"  {axis}: R^2 {f.r_squared:.4f}, residual RMS {f.residual_rms_n:.2f} N")
    if args.out:
        from rtctl.compensation.coefficients import save_coefficients

        save_coefficients(k, args.out, cal.provenance())
        print(f"wrote {args.out}")
    if args.report:
        from rtctl.compensation.report import _plain, write_json

        write_json(
            {"kind": "calibration", "coefficients": k.as_dict(), "fits": _plain(cal.fits)}, args.report
        )
    return 0


def _plate_start(args: argparse.Namespace) -> float | None:
    if args.plate_start_x_mm is not None or args.path is None:
        return args.plate_start_x_mm
    from rtctl.compensation.cutscan import plate_start_from_path
    from rtctl.path import load_path

    return plate_start_from_path(load_path(args.path))


def _tool(args: argparse.Namespace) -> EndMill:
    runout, phase = args.runout_mm, args.runout_phase_deg
    if args.dial_mm is not None:
        if runout or phase:
            raise InputError(
                "give the dial's readings or the runout, not both", field="--dial-mm", value=args.dial_mm
            )
        if len(args.dial_mm) != args.flutes:
            raise InputError(
                f"needs one reading per flute ({args.flutes}, --flutes)",
                field="--dial-mm",
                value=args.dial_mm,
            )
        runout, phase = runout_from_dial(args.dial_mm, source="--dial-mm")
    return EndMill(args.diameter_mm, args.flutes, args.helix_deg, runout, phase)


def _inputs(args: argparse.Namespace, thickness: float) -> PlanInputs:
    rc = (
        np.zeros((3, 3))
        if args.robot_compliance_mm_n is None
        else np.reshape(args.robot_compliance_mm_n, (3, 3))
    )
    coefficients = None
    if getattr(args, "coefficients", None) is not None:
        from rtctl.compensation.coefficients import load_coefficients

        coefficients = load_coefficients(args.coefficients)
    return PlanInputs(
        thickness_mm=thickness,
        model=args.model,
        material=args.material,
        coefficients=coefficients,
        tool=_tool(args),
        cut=CutConditions(args.desired_doc_mm, args.axial_depth_mm, args.feed_mm_min, args.rpm, args.mode),
        plate=PlateGeometry(
            thickness, args.plate_width_mm, args.plate_height_mm, args.base_height_mm, args.base_thickness_mm
        ),
        mesh=MeshSpec(args.mesh_size_mm, args.layers),
        robot_compliance_mm_n=tuple(tuple(float(v) for v in row) for row in rc),
        exclude_exit_columns=args.exclude_exit_columns,
    )


def _print_plan(r: PlanResult) -> None:
    def mm(v: float | None) -> str:
        return "not compensable" if v is None else f"{v:.3f} mm"

    print(
        f"{r.inputs.thickness_mm:g} mm wall: eps rigid {r.eps_rigid:.3f} -> {mm(r.doc_rigid_mm)}, "
        f"compliant {r.eps_compliant:.3f} -> {mm(r.doc_compliant_mm)} ({r.compliant_iterations} iter.); "
        f"angle {r.angle_fit.angle_deg:.3f} -> {r.angle_comp_deg:.3f} deg; equilibrium static "
        f"+{r.equilibrium_offset_mm:.3f} mm; {r.timings_s['total']:.1f} s"
    )
    for note in r.notes:
        print(f"  note: {note}")


def _recipe_prediction(args: argparse.Namespace, r: PlanResult) -> dict[str, Any]:
    """The recipe's plan run through the predictive model (the cell's, rigid by default): the part
    error the scan will measure, with its 90 % interval."""
    import math

    from rtctl.compensation.cell import CellCompliance, load_cell
    from rtctl.compensation.intervals import error_interval
    from rtctl.compensation.predictive import build_plate

    cell = load_cell(args.cell) if args.cell else CellCompliance()
    plate = build_plate(r.inputs, r.grid)
    model = plate.model(cell)
    if args.spatial:
        prog = model.programmed(r.spatial_offset_y_mm, np.tan(np.radians(r.spatial_tilt_deg)))
    elif r.doc_mm is None:
        return {"predicted_mm": None, "interval_mm": None}
    else:
        slope = math.tan(math.radians(r.angle_comp_deg)) if args.angle else 0.0
        prog = model.programmed(r.doc_mm - r.inputs.cut.radial_depth_mm, slope)
    stats = model.predict(prog).stats
    iv = error_interval(plate, cell, prog, None, stats.error_mm)
    what = "rigid cell" if cell.is_rigid else f"cell {cell.source}"
    print(
        f"  this plan, run through the predictive model ({what}): part error {stats.error_mm:+.3f} "
        f"± {iv.interval_mm:.3f} mm (90 %), tilt {stats.tilt_deg:.3f} deg"
    )
    return {"predicted_mm": stats.error_mm, "interval_mm": iv.interval_mm, "interval": iv.as_dict()}


def _calibrate_cell(args: argparse.Namespace) -> int:
    from rtctl.compensation.cli_predictive import run_calibrate_cell

    logging.getLogger("skfem").setLevel(logging.WARNING)
    return run_calibrate_cell(args, _inputs(args, args.thickness_mm))


def _model(args: argparse.Namespace) -> int:
    logging.getLogger("skfem").setLevel(logging.WARNING)  # one INFO line per basis otherwise
    if args.recipe == "predictive":
        from rtctl.compensation.cli_predictive import run_model

        return run_model(args, [_inputs(args, t) for t in args.thickness_mm])
    for flag, given in (("--planed", args.planed), ("--planing-path", args.planing_path)):
        if given:
            raise InputError(f"{flag} belongs to the predictive recipe", source="<cli>", field="--recipe")
    results = [plan_model(_inputs(args, t)) for t in args.thickness_mm]
    predictions = []
    for r in results:
        _print_plan(r)
        predictions.append(_recipe_prediction(args, r))
    if args.out_path is not None and len(results) != 1:
        raise InputError("--out-path takes exactly one --thickness-mm", source="<cli>", field="--out-path")
    if args.out_path is not None:
        r = results[0]
        prov: dict[str, object] = {
            "model": r.inputs.model,
            "thickness_mm": r.inputs.thickness_mm,
            "material": r.inputs.material,
            "angle": args.angle,
            "spatial": args.spatial,
        }
        if args.spatial:
            _write_path(
                args,
                {**prov, "offsets": "spatial: y at the tool tip + tilt, per tool position"},
                spatial_x_mm=r.grid.x_mm,
                spatial_y_mm=r.spatial_offset_y_mm,
                spatial_tilt_deg=r.spatial_tilt_deg,
                plate_start_x_mm=_plate_start(args),
            )
        else:
            if r.doc_mm is None:
                raise InputError(
                    f"the {r.inputs.model} model gives no finite compensation: " + "; ".join(r.notes),
                    source="<cli>",
                    field="--model",
                )
            prov.update(error_fraction=r.eps, compensated_doc_mm=r.doc_mm)
            _write_path(
                args,
                prov,
                static_y_mm=r.doc_mm - r.inputs.cut.radial_depth_mm,
                tilt_deg=r.angle_comp_deg if args.angle else 0.0,
            )
    if args.report:
        from rtctl.compensation.report import plan_report, write_json

        reports = [{**plan_report(r), **pr} for r, pr in zip(results, predictions, strict=True)]
        write_json(
            reports[0] if len(reports) == 1 else {"kind": "model-sweep", "plans": reports}, args.report
        )
    if args.plots:
        from rtctl.compensation.plots import write_plots

        for f in write_plots(results, args.plots):
            print(f"wrote {f}")
    return 0
