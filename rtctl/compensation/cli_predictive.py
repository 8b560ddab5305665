"""``rtctl plan model`` (the predictive plans, its default) and ``rtctl plan calibrate-cell``.

::

    rtctl plan calibrate-cell --planed P.csv --milled M.csv --thickness-mm 6 --path CUT.path \\
        --planing-path PLANING.path --out cell.toml
    rtctl plan calibrate-cell --prior cell.toml --planed P3.csv --milled M3.csv --thickness-mm 3 \\
        --path COMPENSATED.path --out cell2.toml      (update the cell from a later cut's scans)
    rtctl plan model --thickness-mm 3 --cell cell.toml [--planed P3.csv [--planing-path PLANING.path]] \\
        [--spatial] [--angle] --path NOMINAL.path --out-path comp.path --report plan.json

``--recipe thesis`` on ``plan model`` gives the thesis's column-max / series / angle plans
(``rtctl.compensation.cli``).  Handlers return an exit code; bad input raises an RtctlError.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

from rtctl.compensation.cell import PARAMS, CellCompliance, cell_track_record, load_cell, save_cell
from rtctl.compensation.cellfit import fit_cell
from rtctl.compensation.clouds import cloud_from_args
from rtctl.compensation.cutscan import CutGeometry, cut_band_face, cut_geometry, programmed_depth_mm
from rtctl.compensation.measure import load_point_cloud
from rtctl.compensation.planing import PlaningPass, planing_pass
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.predictive import (
    Kind,
    Plate,
    PredictiveResult,
    build_plate,
    plate_keys,
    predictive_plans,
)
from rtctl.compensation.uncertainty import track_record_text
from rtctl.errors import InputError
from rtctl.path import ToolPath, load_path


def kind_of(spatial: bool, angle: bool) -> Kind:
    return ("spatial" if spatial else "static") + (" + angle" if angle else "")  # type: ignore[return-value]


def _cell(args: argparse.Namespace) -> CellCompliance:
    return load_cell(args.cell) if args.cell else CellCompliance()


def _need_path(args: argparse.Namespace, why: str) -> ToolPath:
    if args.path is None:
        raise InputError(f"--path (the nominal path) is needed {why}", source="<cli>", field="--path")
    return load_path(args.path)


def _planing(args: argparse.Namespace, planed: Any, where: CutGeometry, plate: Plate) -> PlaningPass | None:
    """``--planing-path``: the pass that made the planed face, its depth measured on ``planed``."""
    if args.planing_path is None:
        return None
    return planing_pass(planed, load_path(args.planing_path), where, plate.grid.geometry, str(args.planed))


def base_programmed(args: argparse.Namespace, plate: Plate, cell: CellCompliance) -> Any:
    """With ``--planed``: the nominal path's programmed depth past the measured planed face, or
    with ``--planing-path`` past the planing pass plus its spring-back on ``cell``."""
    if not args.planed:
        return None
    path = _need_path(args, "with --planed (its poses say where the cut runs)")
    geo = plate.grid.geometry
    where = cut_geometry(path, geo, plate.inputs.tool.radius_mm, args.plate_start_x_mm)
    planed = load_point_cloud(args.planed)
    planing = _planing(args, planed, where, plate)
    g = plate.grid
    if planing is not None:
        rel = planing.nominal_mm(path, where, g.x_mm, g.z_mm, plate.inputs.cut.radial_depth_mm)
        return rel + planing.springback_mm(plate.model(cell))
    face = cut_band_face(planed, where, geo, str(args.planed))
    return programmed_depth_mm(path, where, face, g.x_mm, g.z_mm)


def print_result(r: PredictiveResult, kind: Kind) -> None:
    n = r.none.stats
    p = r.plans[kind]
    s = p.prediction.stats
    off = p.offset_y_mm
    offset = f"+{off[0]:.3f} mm" if not p.spatial else f"+{off.min():.3f}..{off.max():.3f} mm"
    tilt = "" if not p.angle else f", tool tilt {p.tilt_deg.mean():.3f} deg"
    cell = "rigid cell" if r.cell.is_rigid else f"cell {r.cell.source}"
    ni, pi = r.none_interval, p.interval
    assert ni is not None and pi is not None
    print(
        f"{r.inputs.thickness_mm:g} mm wall (predictive, {cell}): "
        f"uncompensated: predicted error {n.error_mm:+.3f} ± {ni.interval_mm:.3f} mm (90 %), "
        f"tilt {n.tilt_deg:.3f} deg; {kind}: offset {offset}{tilt} -> target error {s.error_mm:+.4f} mm "
        f"(the plan drives the model's error there), the cut will measure within ± {pi.interval_mm:.3f} mm "
        f"of it (90 %); tilt {s.tilt_deg:.3f} deg, flatness {s.flatness_rms_mm:.4f} mm RMS "
        f"({p.iterations} Newton steps, {p.prediction.iterations} per equilibrium)"
    )
    print(
        f"  interval: t({pi.dof:g} dof) x sqrt(cell covariance {pi.sigma_param_mm:.4f}^2 + "
        f"model form {pi.sigma_model_mm:.4f}^2) mm; model form: {r.cell.model_form.source}"
    )
    if r.cell.cuts:
        print(f"  the cell's own cuts: {track_record_text(cell_track_record(r.cell))}")
    for note in pi.notes:
        print(f"  note: {note}")


def write_plan_path(args: argparse.Namespace, r: PredictiveResult, kind: Kind) -> None:
    from rtctl.compensation.cutscan import plate_start_from_path
    from rtctl.compensation.pathout import compensated_path
    from rtctl.path import save_path

    nominal = _need_path(args, "for --out-path")
    p = r.plans[kind]
    s = p.prediction.stats
    prov: dict[str, object] = {
        "model": "predictive",
        "plan": kind,
        "thickness_mm": r.inputs.thickness_mm,
        "material": r.inputs.material,
        "cell": r.cell.source if not r.cell.is_rigid else "rigid",
        "target_error_mm": s.error_mm,
        "interval_mm": None if p.interval is None else p.interval.interval_mm,
        "predicted_tilt_deg": s.tilt_deg,
        "predicted_flatness_rms_mm": s.flatness_rms_mm,
    }
    if p.spatial:
        x0 = args.plate_start_x_mm if args.plate_start_x_mm is not None else plate_start_from_path(nominal)
        out = compensated_path(
            nominal,
            provenance=prov,
            spatial_x_mm=r.model.grid.x_mm,
            spatial_y_mm=p.offset_y_mm,
            spatial_tilt_deg=p.tilt_deg if p.angle else None,
            plate_start_x_mm=x0,
        )
    else:
        out = compensated_path(
            nominal, provenance=prov, static_y_mm=float(p.offset_y_mm[0]), tilt_deg=float(p.tilt_deg[0])
        )
    save_path(out, args.out_path)
    print(f"wrote {args.out_path}")


def run_model(args: argparse.Namespace, inputs: list[PlanInputs]) -> int:
    cell = _cell(args)
    kind = kind_of(args.spatial, args.angle)
    if args.out_path is not None and len(inputs) != 1:
        raise InputError("--out-path takes exactly one --thickness-mm", source="<cli>", field="--out-path")
    if args.planed and len(inputs) != 1:
        raise InputError("--planed is the scan of one plate: give one --thickness-mm", field="--planed")
    if args.planing_path is not None and not args.planed:
        raise InputError(
            "--planing-path needs --planed (the planing pass's depth is measured on the planed scan)",
            source="<cli>",
            field="--planing-path",
        )
    results = []
    for inp in inputs:
        plate = build_plate(inp)
        r = predictive_plans(plate, cell, (kind,), base_programmed(args, plate, cell))
        print_result(r, kind)
        results.append(r)
    if args.out_path is not None:
        write_plan_path(args, results[0], kind)
    if args.report:
        from rtctl.compensation.report import write_json

        reps = [r.report() for r in results]
        write_json(reps[0] if len(reps) == 1 else {"kind": "predictive-sweep", "plans": reps}, args.report)
    return 0


def _fix(values: list[str] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in values or []:
        name, sep, val = item.partition("=")
        if not sep or name not in PARAMS:
            raise InputError(
                f"expected NAME=VALUE with NAME one of {', '.join(PARAMS)}", field="--fix", value=item
            )
        try:
            out[name] = float(val)
        except ValueError:
            raise InputError("not a number", field="--fix", value=item) from None
    return out


def run_calibrate_cell(args: argparse.Namespace, inputs: PlanInputs) -> int:
    path = _need_path(args, "(the cut that was run)")
    prior = load_cell(args.prior) if args.prior else None
    plate = build_plate(inputs)
    geo = plate.grid.geometry
    where = cut_geometry(path, geo, inputs.tool.radius_mm, args.plate_start_x_mm)
    keys = plate_keys(inputs)
    planed = cloud_from_args(args, args.planed)  # --frames/--transform/--crop-* (compensation.clouds)
    fit = fit_cell(
        plate.model,
        planed,
        cloud_from_args(args, args.milled),
        path,
        where,
        fixed=_fix(args.fix),
        identify_tol_mm=args.identify_tol_mm,
        sources=(str(args.planed), str(args.milled)),
        plate=keys,
        prior=prior,
        thickness_mm=inputs.thickness_mm,
        planing=_planing(args, planed, where, plate),
    )
    c = fit.cell
    what = f"updated from {args.prior} with" if prior else "fitted on"
    print(
        f"cell {what} the {inputs.thickness_mm:g} mm cut ({fit.n_points} points in {fit.n_bins} bins, "
        f"{fit.n_rejected} outliers rejected; registration: {fit.registration.method}"
        + (
            f", milled offset {fit.registration.offset_mm:+.4f} mm"
            if fit.registration.method != "none"
            else ""
        )
        + f"): vise {c.vise_rad_per_n_mm:.3e} ± {fit.sigma['vise_rad_per_n_mm']:.1e} rad/(N·mm) "
        f"(stiffness {1 / c.vise_rad_per_n_mm if c.vise_rad_per_n_mm else float('inf'):.3g} N·mm/rad), "
        f"translational {c.translational_mm_per_n:.3e} ± {fit.sigma['translational_mm_per_n']:.1e} mm/N; "
        f"correlation {fit.correlation:+.2f}"
    )
    if fit.registration.method == "none":
        print(f"  registration: none ({fit.registration.reason})")
    if fit.prior_predicted_mm is not None and fit.prior_interval_mm is not None:
        print(
            f"  before this cut the prior cell predicted {fit.prior_predicted_mm:+.4f} ± "
            f"{fit.prior_interval_mm:.4f} mm (90 %) for it; measured {fit.measured_error_mm:+.4f} mm: "
            + ("inside" if fit.prior_inside else "OUTSIDE")
        )
    print(
        f"  measured error {fit.measured_error_mm:+.4f} mm, "
        f"the fitted model predicts {fit.predicted_error_mm:+.4f} ± {fit.interval_mm:.4f} mm (90 %); "
        f"residual RMS {fit.rms_residual_mm:.4f} mm; 1 sigma of each moves the predicted error "
        + ", ".join(f"{k} {v:.4f} mm" for k, v in fit.effect_sigma_mm.items())
    )
    mf = c.model_form
    print(f"  model-form term {mf.sigma_mm:.4f} mm ({mf.dof:g} dof): {mf.source}")
    print(f"  measured errors: {track_record_text(cell_track_record(c))}")
    for note in fit.notes:
        print(f"  note: {note}")
    details = {
        "thickness_mm": inputs.thickness_mm,
        "planed": str(args.planed),
        "milled": str(args.milled),
        "path": str(args.path),
        "planing_path": None if args.planing_path is None else str(args.planing_path),
        "prior": None if prior is None else str(args.prior),
        **{f"{k}_sigma": fit.sigma[k] for k in PARAMS},
        "correlation": fit.correlation,
        "rms_residual_mm": fit.rms_residual_mm,
        "measured_error_mm": fit.measured_error_mm,
        "predicted_error_mm": fit.predicted_error_mm,
        "outliers_rejected": fit.n_rejected,
        "registration": fit.registration.method,
    }
    cell = replace(c, fit=details, source=str(args.out) if args.out else "<calibrate-cell>")
    if args.out:
        save_cell(cell, args.out)
        print(f"wrote {args.out}")
    if args.report:
        from rtctl.compensation.report import write_json

        write_json(
            {
                "kind": "cell-calibration",
                **fit.as_dict(),
                "track_record": cell_track_record(c),
                "plate": keys,
            },
            args.report,
        )
    return 0


def add_cell_arguments(m: argparse.ArgumentParser) -> None:
    """``plan model``'s options for the predictive plans."""
    m.add_argument(
        "--recipe",
        choices=("predictive", "thesis"),
        default="predictive",
        help="predictive (default): the predicted face's mean plane at the desired depth; "
        "thesis: the thesis's column-max / series / angle plans (§4.4-4.5)",
    )
    m.add_argument("--cell", type=Path, help="cell compliance file from calibrate-cell (default: rigid cell)")
    m.add_argument(
        "--planed", type=Path, help="scan of this plate's planed face (predictive; default: nominal face)"
    )
    add_planing_argument(m)


def add_planing_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--planing-path",
        type=Path,
        help="the path of the planing pass that made the planed face: depths are taken past it plus its "
        "spring-back (measured on --planed's raw band), not past the planed scan's plane, whose "
        "registration error would go into every plan",
    )


def add_calibrate_cell(psub: Any, part_options: Any, common_out: Any) -> argparse.ArgumentParser:
    c = psub.add_parser(
        "calibrate-cell", help="fit the cell's own compliance (vise, tool) from one measured cut"
    )
    c.add_argument(
        "--planed", type=Path, required=True, help="scan of the planed face (see the point-cloud options)"
    )
    c.add_argument("--milled", type=Path, required=True, help="scan of the milled face")
    add_planing_argument(c)
    c.add_argument("--thickness-mm", type=float, required=True, help="the wall's thickness before that cut")
    c.add_argument("--out", type=Path, help="write the cell file here (rtctl-cell/2, TOML)")
    c.add_argument(
        "--prior",
        type=Path,
        help="a cell file fitted before (with its covariance): this cut updates it (mean and covariance)",
    )
    c.add_argument(
        "--fix", action="append", metavar="NAME=VALUE", help=f"hold a parameter: {', '.join(PARAMS)}"
    )
    c.add_argument(
        "--identify-tol-mm",
        type=float,
        default=0.01,
        help="a parameter is identified when 1 sigma of it moves the predicted part error at most this",
    )
    part_options(c)
    common_out(c)
    return c
