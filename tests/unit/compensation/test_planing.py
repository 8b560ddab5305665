"""Depths past the planing pass (rtctl/compensation/planing.py): the planed scan's registration
error stays out of the cell's fit, the planing depth is measured within one scan, and a scan that
cannot give it is refused.

The scans are made from the planner's own model with known parameters (this tests the arithmetic
of the reference, not the physics: the robustness study does that on the twin).  The planing pass
takes an even stock off a flat raw face and springs back as the model says; the cut then runs
1 mm past the planing pass.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from rtctl.compensation.cell import CellCompliance
from rtctl.compensation.cellfit import fit_cell
from rtctl.compensation.cutscan import CutGeometry
from rtctl.compensation.planing import PlaningPass, measured_planing_depth_mm, planing_pass
from rtctl.compensation.planner import PlanInputs
from rtctl.compensation.predictive import Plate, build_plate
from rtctl.errors import InputError, PointCloudError
from rtctl.examples import TIP_Z_MM, thesis_cut_path

from .conftest import FAST

TRUE = CellCompliance(vise_rad_per_n_mm=1.8e-6, translational_mm_per_n=1e-4)
WHERE = CutGeometry(plate_start_x_mm=1500.0, vise_z_mm=TIP_Z_MM - 10.0, tool_radius_mm=12.7)
STOCK_MM = 0.15
PLANING = thesis_cut_path(0.0, 41.0)
CUT = thesis_cut_path(1.0)


@pytest.fixture(scope="module")
def plate() -> Plate:
    return build_plate(PlanInputs(thickness_mm=6.0, material="6061-T6-thesis", **FAST))  # type: ignore[arg-type]


def scans(
    plate: Plate, *, planed_offset_mm: float = 0.0, noise_mm: float = 0.02, raw: bool = True, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """(planed, milled) clouds, base frame: the cut band and, with ``raw``, the raw band below it;
    the planed cloud shifted ``planed_offset_mm`` along the normal as a whole (its registration)."""
    rng = np.random.default_rng(seed)
    m = plate.model(TRUE)
    shape = (m.grid.x_mm.size, m.z_mm.size)
    spring = m.predict(np.full(shape, STOCK_MM)).deflection_mm  # the planing pass's
    depth = m.predict(1.0 + spring).depth_mm  # the cut, 1 mm past the planing pass
    at = lambda f, x, z: RegularGridInterpolator((m.grid.x_mm, m.z_mm), f)(np.stack([x, z], axis=1))  # noqa: E731
    x, z = (
        a.ravel() for a in np.meshgrid(np.arange(2.0, 48.0, 1.0), np.arange(11.0, 44.0, 1.0), indexing="ij")
    )
    planed_y = -at(spring, x, z)  # the planing edge runs at base Y 0
    milled_y = planed_y + at(depth, x, z)
    xr, zr = (
        a.ravel() for a in np.meshgrid(np.arange(2.0, 48.0, 1.0), np.arange(5.6, 9.0, 0.5), indexing="ij")
    )
    raw_y = np.full(xr.size, -STOCK_MM)

    def cloud(xs: np.ndarray, ys: np.ndarray, zs: np.ndarray, offset: float) -> np.ndarray:
        y = ys + rng.normal(0.0, noise_mm, ys.size) + offset
        return np.stack([xs + WHERE.plate_start_x_mm, y, zs + WHERE.vise_z_mm], axis=1)

    xs_p, zs_p = (np.concatenate([x, xr]), np.concatenate([z, zr])) if raw else (x, z)
    planed = cloud(xs_p, np.concatenate([planed_y, raw_y]) if raw else planed_y, zs_p, planed_offset_mm)
    milled = cloud(np.concatenate([x, xr]), np.concatenate([milled_y, raw_y]), np.concatenate([z, zr]), 0.0)
    return planed, milled


def test_the_cut_past_the_planing_pass_is_its_programmed_offset(plate: Plate) -> None:
    p = PlaningPass(PLANING, 0.1, "planed.csv")
    rel = p.relative_mm(CUT, WHERE, plate.grid.x_mm, plate.grid.z_mm)
    assert rel == pytest.approx(np.ones_like(rel), abs=1e-9)


def test_the_planing_depth_is_measured_within_one_scan_whatever_its_registration(plate: Plate) -> None:
    g = plate.grid.geometry
    m = plate.model(TRUE)
    true_depth = (
        m.desired_doc_mm - m.predict(np.full((m.grid.x_mm.size, m.z_mm.size), STOCK_MM)).stats.error_mm
    )
    for offset in (0.0, 0.03, -0.03):
        planed, _ = scans(plate, planed_offset_mm=offset, noise_mm=0.0)
        assert measured_planing_depth_mm(planed, WHERE, g, "planed.csv") == pytest.approx(
            true_depth, abs=0.002
        )


def test_the_spring_back_found_is_the_one_that_left_the_planed_face(plate: Plate) -> None:
    m = plate.model(TRUE)
    shape = (m.grid.x_mm.size, m.z_mm.size)
    truth = m.predict(np.full(shape, STOCK_MM))
    measured = m.desired_doc_mm - truth.stats.error_mm
    got = PlaningPass(PLANING, measured, "planed.csv").springback_mm(m)
    assert float(truth.deflection_mm.mean()) > 0.005  # a spring-back worth finding
    assert got == pytest.approx(truth.deflection_mm, abs=2e-5)


def test_the_planed_scans_registration_does_not_move_the_cell_fitted_past_the_planing_pass(
    plate: Plate,
) -> None:
    g = plate.grid.geometry
    fits = {}
    for offset in (0.0, 0.03):
        planed, milled = scans(plate, planed_offset_mm=offset)
        pp = planing_pass(planed, PLANING, WHERE, g, "planed.csv")
        fits[offset] = (
            fit_cell(plate.model, planed, milled, CUT, WHERE, planing=pp),
            fit_cell(plate.model, planed, milled, CUT, WHERE),  # past the planed scan's plane
        )
    m = plate.model(TRUE)
    shape = (m.grid.x_mm.size, m.z_mm.size)

    def error_mm(fit: object) -> float:  # the fitted cell's error of a 1 mm cut on this plate
        return float(plate.model(fit.cell).predict(np.full(shape, 1.0)).stats.error_mm)  # type: ignore[attr-defined]

    (past_planing_0, past_scan_0), (past_planing_3, past_scan_3) = fits[0.0], fits[0.03]
    want = float(m.predict(np.full(shape, 1.0)).stats.error_mm)
    assert error_mm(past_planing_0) == pytest.approx(want, abs=0.005)
    assert error_mm(past_planing_3) == pytest.approx(error_mm(past_planing_0), abs=0.001)
    # The same 30 µm moves the fit that takes its depths past the scan's plane.
    assert abs(error_mm(past_scan_3) - error_mm(past_scan_0)) > 0.01


def test_a_planed_scan_without_the_raw_face_is_refused_by_name(plate: Plate) -> None:
    planed, _ = scans(plate, raw=False)
    with pytest.raises(PointCloudError, match="raw face below the cut") as e:
        planing_pass(planed, PLANING, WHERE, plate.grid.geometry, "planed-3mm.csv")
    assert e.value.source == "planed-3mm.csv"


def test_a_face_no_planing_pass_could_leave_is_refused(plate: Plate) -> None:
    planed, _ = scans(plate)
    planed[:, 1] += np.where(planed[:, 2] - WHERE.vise_z_mm < 10.0, 1.5, 0.0)  # raw face 1.5 mm deeper
    with pytest.raises(PointCloudError, match="not of a planed plate"):
        measured_planing_depth_mm(planed, WHERE, plate.grid.geometry, "planed.csv")


@pytest.mark.slow
def test_cli_calibrate_cell_and_plan_model_take_the_planing_path(tmp_path: Path) -> None:
    """``calibrate-cell --planing-path`` on scans whose planed cloud is 30 µm off: the cell comes
    out as without the offset; ``plan model --planed --planing-path`` plans the plate with it."""
    from rtctl.cli import main
    from rtctl.compensation.cell import load_cell
    from rtctl.compensation.fem import MeshSpec
    from rtctl.path import save_path

    cli_plate = build_plate(PlanInputs(thickness_mm=6.0, material="6061-T6-thesis", mesh=MeshSpec(5.0, 1)))
    planed, milled = scans(cli_plate, planed_offset_mm=0.03)
    for name, pts in (("planed", planed), ("milled", milled)):
        (tmp_path / f"{name}.csv").write_text(
            "x,y,z\n" + "\n".join(",".join(f"{v:.5f}" for v in p) for p in pts)
        )
    save_path(CUT, tmp_path / "cut.path")
    save_path(PLANING, tmp_path / "planing.path")
    common = ["--planed", str(tmp_path / "planed.csv"), "--planing-path", str(tmp_path / "planing.path")]
    fast = ["--mesh-size-mm", "5", "--material", "6061-T6-thesis", "--path", str(tmp_path / "cut.path")]
    argv = [
        "plan",
        "calibrate-cell",
        *common,
        "--milled",
        str(tmp_path / "milled.csv"),
        "--thickness-mm",
        "6",
    ]
    assert main([*argv, *fast, "--out", str(tmp_path / "cell.toml")]) == 0
    cell = load_cell(tmp_path / "cell.toml")
    assert cell.fit["planing_path"] == str(tmp_path / "planing.path")
    m = cli_plate.model(TRUE)
    shape = (m.grid.x_mm.size, m.z_mm.size)
    want = float(m.predict(np.full(shape, 1.0)).stats.error_mm)
    assert float(cli_plate.model(cell).predict(np.full(shape, 1.0)).stats.error_mm) == pytest.approx(
        want, abs=0.005
    )
    rep = tmp_path / "plan.json"
    argv = ["plan", "model", "--thickness-mm", "6", "--cell", str(tmp_path / "cell.toml"), *common]
    assert main([*argv, *fast, "--report", str(rep)]) == 0
    # The nominal cut, planned past the planing pass on the cell it was fitted with, is predicted
    # to leave the error the scans measured: what the wall gave in the cut less what it gave in
    # the planing pass.
    spring = m.predict(np.full(shape, STOCK_MM)).deflection_mm
    measured = float(m.predict(1.0 + spring).stats.error_mm)
    none = json.loads(rep.read_text())["predicted_none"]
    assert none["predicted_mm"] == pytest.approx(measured, abs=0.005)
    assert measured < want - 0.03  # the planing pass's spring-back is in it


def test_a_planing_path_that_did_not_make_this_face_is_refused(plate: Plate) -> None:
    g = plate.grid
    for wrong in (CUT, thesis_cut_path(-1.0)):  # the cut's own path; a pass a millimetre off
        p = PlaningPass(wrong, 0.1, "planed.csv")
        with pytest.raises(InputError, match="not the pass that made") as e:
            p.nominal_mm(CUT, WHERE, g.x_mm, g.z_mm, 1.0)
        assert e.value.field == "--planing-path"
    ok = PlaningPass(PLANING, 0.1, "planed.csv").nominal_mm(CUT, WHERE, g.x_mm, g.z_mm, 1.0)
    assert float(ok.mean()) == pytest.approx(1.0)
