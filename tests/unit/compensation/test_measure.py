"""Point-cloud analysis: planes, RMS, depth, error, and clear errors on bad files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from rtctl.compensation.measure import (
    analyse_cut,
    fit_plane,
    load_point_cloud,
    parse_point_cloud,
    register_on_band,
)
from rtctl.errors import InputError, PointCloudError

EXAMPLES = Path(__file__).resolve().parents[3] / "examples" / "planner"


def _face(depth_mm: float, tilt_deg: float, noise_mm: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x, z = rng.uniform(0, 50, 500), rng.uniform(0, 35, 500)
    y = depth_mm + math.tan(math.radians(tilt_deg)) * (z - 17.5) + rng.normal(0, noise_mm, 500)
    return np.stack([x, y, z], axis=1)


def test_depth_error_eps_and_angle_of_a_known_cut() -> None:
    m = analyse_cut(_face(0.0, 0.0, 0.026, 1), _face(0.73, 0.4, 0.026, 2), 1.0)
    assert m.actual_doc_mm == pytest.approx(0.73, abs=0.01)
    assert m.error_mm == pytest.approx(0.27, abs=0.01)  # the thesis's 3 mm wall (table 3.1)
    assert m.error_fraction == pytest.approx(0.27, abs=0.01)
    assert m.angle_between_deg == pytest.approx(0.4, abs=0.05)
    assert m.planed.rms_residual_mm == pytest.approx(0.026, rel=0.15)


def test_example_clouds_give_the_thesis_4mm_error() -> None:
    m = analyse_cut(
        load_point_cloud(EXAMPLES / "planed-4mm.csv"), load_point_cloud(EXAMPLES / "milled-4mm.csv"), 1.0
    )
    assert m.error_mm == pytest.approx(0.22, abs=0.01)


def test_header_and_comments_are_accepted() -> None:
    text = "# scan\nx,y,z\n" + "\n".join(f"{i},{0.001 * i},{i % 3}" for i in range(12))
    assert parse_point_cloud(text).shape == (12, 3)


@pytest.mark.parametrize(
    ("text", "line", "field"),
    [
        ("x,y,z\n1,2,3\n1,2\n", 3, None),
        ("x,y,z\n1,2,3\n4,abc,6\n", 3, "y"),
        ("1,2,3\n4,5,nan\n", 2, "z"),
    ],
)
def test_malformed_csv_names_line_and_field(text: str, line: int, field: str | None) -> None:
    with pytest.raises(PointCloudError) as exc:
        parse_point_cloud(text, source="scan.csv")
    assert exc.value.line == line
    assert exc.value.field == field
    assert str(exc.value).startswith(f"scan.csv:{line}: ")


def test_too_few_points_and_a_line_of_points_are_refused() -> None:
    with pytest.raises(PointCloudError, match="at least"):
        parse_point_cloud("1,2,3\n4,5,6\n")
    line = np.array([[i, 0.0, 2.0 * i] for i in range(20)], float)
    with pytest.raises(PointCloudError, match="line"):
        fit_plane(line)


def test_missing_file_is_a_point_cloud_error(tmp_path: Path) -> None:
    with pytest.raises(PointCloudError, match="cannot read"):
        load_point_cloud(tmp_path / "nope.csv")


def test_robust_plane_rejects_injected_outliers_and_says_how_many() -> None:
    rng = np.random.default_rng(5)
    planed, milled = _face(0.0, 0.0, 0.01, 1), _face(0.8, 0.0, 0.01, 2)
    bad = rng.choice(len(milled), 25, replace=False)  # 5 % spray: 0.3..2 mm off the face
    milled[bad, 1] += rng.choice([-1.0, 1.0], 25) * rng.uniform(0.3, 2.0, 25)
    m = analyse_cut(planed, milled, 1.0)
    assert m.milled.n_rejected == 25 and m.planed.n_rejected == 0
    assert set(np.flatnonzero(~m.milled.inliers)) == set(bad)
    assert m.error_mm == pytest.approx(0.2, abs=0.003)
    assert m.as_dict()["milled_outliers_rejected"] == 25
    plain = fit_plane(milled, robust=False)  # what the plain fit made of the same cloud
    assert plain.rms_residual_mm > 10 * m.milled.rms_residual_mm


def test_a_cloud_that_is_not_one_face_is_refused() -> None:
    # A face in 40 % of the cloud, the rest scattered through 10 mm (an uncropped scan of the cell).
    a, rng = _face(0.0, 0.0, 0.01, 1), np.random.default_rng(4)
    b = _face(0.0, 0.0, 0.01, 2)
    b[:, 1] = rng.uniform(-5.0, 5.0, len(b))
    with pytest.raises(PointCloudError, match="keeps too few points") as exc:
        fit_plane(np.concatenate([a[:200], b[:300]]), "scatter.csv")
    assert exc.value.source == "scatter.csv"
    # The face in 60 %: the plane is the face's, the scattered points rejected.
    p = fit_plane(np.concatenate([a[:300], b[:200]]), "two.csv")
    assert abs(p.normal[1]) > 0.999
    assert p.n_rejected > 190 and abs(p.distance_mm(np.zeros((1, 3)))[0]) < 0.005


def _band_scan(depth_cut_mm: float, reg_offset_mm: float, reg_tilt_deg: float, seed: int) -> np.ndarray:
    """A scan of the raw band z 0..9 (never cut) and the cut band 11..45, with a registration error:
    an offset along the normal and a tilt about the feed axis (through z = 0)."""
    rng = np.random.default_rng(seed)
    x, z = rng.uniform(0, 50, 1500), rng.uniform(0, 45, 1500)
    keep = (z < 9.0) | (z > 11.0)
    x, z = x[keep], z[keep]
    y = np.where(z > 10.0, depth_cut_mm, 0.0) + rng.normal(0, 0.008, x.size)
    y += reg_offset_mm + math.tan(math.radians(reg_tilt_deg)) * z
    return np.stack([x, y, z], axis=1)


def test_registration_on_the_raw_band_removes_a_known_offset_and_does_not_extrapolate_a_tilt() -> None:
    planed = _band_scan(0.0, 0.0, 0.0, 1)
    milled = _band_scan(0.85, 0.025, 0.01, 2)  # the scanner sat 0.025 mm and 0.01 deg (its accuracy) off
    plain = analyse_cut(planed[planed[:, 2] > 11], milled[milled[:, 2] > 11], 1.0)
    assert plain.error_mm == pytest.approx(0.15 - 0.025 - math.tan(math.radians(0.01)) * 28, abs=0.003)
    reg = analyse_cut(planed, milled, 1.0, raw_band_z_mm=(0.5, 8.5))
    assert reg.registration.method == "raw band"
    assert reg.registration.offset_mm == pytest.approx(0.025 + math.tan(math.radians(0.01)) * 4.5, abs=0.002)
    # The tilt about the feed axis is left in (the band cannot resolve it: ~0.1 deg of noise on a
    # few mm): what remains of it is the scan's 0.01 deg over the ~24 mm to the cut's middle.
    assert reg.registration.tilt_z_deg == 0.0
    assert reg.error_mm == pytest.approx(0.15, abs=0.008)
    assert abs(reg.error_mm - 0.15) < 0.25 * abs(plain.error_mm - 0.15)
    # A scan of the cut band only: nothing to register on, and it says so.
    none = analyse_cut(planed, milled[milled[:, 2] > 11], 1.0, raw_band_z_mm=(0.5, 8.5))
    assert none.registration.method == "none" and "too few" in none.registration.reason


@pytest.mark.parametrize(
    ("band", "scan", "field"),
    [
        ((8.5, 0.5), "planed", "raw_band_z_mm"),  # high first
        ((0.5, float("nan")), "planed", "raw_band_z_mm"),
        ((0.5, 8.5), "milled", "points"),  # the milled scan is not N x 3
    ],
)
def test_register_on_band_refuses_a_bad_band_or_scan_by_name(
    band: tuple[float, float], scan: str, field: str
) -> None:
    planed = _band_scan(0.0, 0.0, 0.0, 1)
    milled = _band_scan(0.85, 0.025, 0.0, 2)
    if field == "points":
        milled = milled[:, :2]
    with pytest.raises(InputError) as exc:
        register_on_band(planed, milled, band, sources=("planed", "milled"))
    assert exc.value.field == field
    if field == "points":
        assert exc.value.source == scan


def test_a_noisy_band_does_not_tilt_the_measured_face() -> None:
    # Ten pairs of honest-noise scans with no tilt at all: a tilt fitted on the band and carried up
    # the cut would scatter the measured error by ~0.05 mm; the offset alone leaves the noise's few µm.
    errs = []
    for k in range(10):
        planed = _band_scan(0.0, 0.0, 0.0, 10 + 2 * k)
        milled = _band_scan(0.85, 0.02, 0.0, 11 + 2 * k)
        errs.append(analyse_cut(planed, milled, 1.0, raw_band_z_mm=(0.5, 4.0)).error_mm)
    assert max(abs(e - 0.15) for e in errs) < 0.01, errs


def test_plan_measure_registers_on_the_raw_band_given(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from rtctl.cli import main

    for name, pts in (("p", _band_scan(0.0, 0.0, 0.0, 3)), ("m", _band_scan(0.85, 0.02, 0.0, 4))):
        (tmp_path / f"{name}.csv").write_text(
            "x,y,z\n" + "\n".join(",".join(f"{v:.5f}" for v in q) for q in pts)
        )
    argv = ["plan", "measure", "--planed", str(tmp_path / "p.csv"), "--milled", str(tmp_path / "m.csv")]
    assert main([*argv, "--raw-band-z-mm", "0.5", "8.5"]) == 0
    out = capsys.readouterr().out
    assert "registration on the raw band" in out
    err = float(out.split("error ")[1].split(" mm")[0])
    assert err == pytest.approx(0.15, abs=0.008)
