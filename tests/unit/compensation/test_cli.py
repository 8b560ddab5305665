"""``rtctl plan``: exit codes, files written, and one-line errors (never a traceback)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rtctl.cli import main
from rtctl.path import load_path

ROOT = Path(__file__).resolve().parents[3]
NOMINAL = ROOT / "examples" / "thesis-cut.path"
EX = ROOT / "examples" / "planner"
FAST = ["--mesh-size-mm", "5", "--layers", "1"]


def test_data_driven_writes_the_thesis_table_3_2_offset(tmp_path: Path) -> None:
    out, rep = tmp_path / "c.path", tmp_path / "r.json"
    rc = main(
        [
            "plan",
            "data-driven",
            "--error-mm",
            "0.22",
            "--path",
            str(NOMINAL),
            "--out-path",
            str(out),
            "--report",
            str(rep),
        ]
    )
    assert rc == 0
    p = load_path(out)
    assert p.static_offset_mm_deg[1] == pytest.approx(1 / (1 - 0.22) - 1)  # 1.28 mm programmed
    assert p.provenance["model"] == "data-driven"
    assert json.loads(rep.read_text())["compensated_doc_mm"] == pytest.approx(1.2821, abs=1e-4)


def test_measure_from_the_example_clouds(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        ["plan", "measure", "--planed", str(EX / "planed-4mm.csv"), "--milled", str(EX / "milled-4mm.csv")]
    )
    assert rc == 0
    assert "actual radial depth 0.77" in capsys.readouterr().out


@pytest.mark.slow
def test_model_with_angle_and_spatial_writes_paths_report_and_plots(tmp_path: Path) -> None:
    out, rep, plots = tmp_path / "m.path", tmp_path / "m.json", tmp_path / "plots"
    assert (
        main(
            [
                "plan",
                "model",
                "--recipe",
                "thesis",
                "--thickness-mm",
                "3",
                "--model",
                "compliant",
                "--angle",
                *FAST,
                "--path",
                str(NOMINAL),
                "--out-path",
                str(out),
                "--report",
                str(rep),
                "--plots",
                str(plots),
            ]
        )
        == 0
    )
    p = load_path(out)
    r = json.loads(rep.read_text())
    assert p.static_offset_mm_deg[1] == pytest.approx(
        r["thesis_method"]["compensated_doc_compliant_mm"] - 1, abs=1e-6
    )
    assert p.static_offset_mm_deg[5] == pytest.approx(-r["thesis_method"]["angle_compensation_deg"], abs=1e-6)
    assert p.static_offset_mm_deg[5] < 0
    assert {f.name for f in plots.iterdir()} == {"forces.png", "deflection.png", "angle_fit.png"}
    # The recipe's plan run through the predictive model, with its interval (rigid cell: the
    # model-form prior's 2.353 x 0.0128 mm): the thesis's rule over-compensates, a negative error.
    assert r["predicted_mm"] < 0 and r["interval_mm"] == pytest.approx(2.3534 * 0.0128, rel=1e-3)
    sp = tmp_path / "s.path"
    assert (
        main(
            [
                "plan",
                "model",
                "--recipe",
                "thesis",
                "--thickness-mm",
                "3",
                "--spatial",
                *FAST,
                "--path",
                str(NOMINAL),
                "--out-path",
                str(sp),
            ]
        )
        == 0
    )
    s = load_path(sp)
    assert s.point_offsets_mm_deg is not None
    # Offsets vary along the plate (x 1500..1550 in the example's provenance) and cut deeper there.
    on_plate = (s.points_mm_deg[:, 0] >= 1500) & (s.points_mm_deg[:, 0] <= 1540)
    assert np.ptp(s.point_offsets_mm_deg[on_plate, 1]) > 0.001
    assert np.all(s.point_offsets_mm_deg[on_plate, 5] < 0)


@pytest.mark.slow
def test_sweep_writes_the_depth_per_thickness_plot(tmp_path: Path) -> None:
    plots = tmp_path / "p"
    assert (
        main(
            [
                *("plan", "model", "--recipe", "thesis", "--thickness-mm", "4", "6", "--model", "rigid"),
                *(*FAST, "--plots", str(plots)),
            ]
        )
        == 0
    )
    assert (plots / "depth_per_thickness.png").stat().st_size > 1000


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["plan", "data-driven", "--error-fraction", "1.0"], "diverges"),
        (["plan", "data-driven", "--error-mm", "0.2", "--nominal-doc-mm", "-1"], "--nominal-doc-mm"),
        (["plan", "model", "--thickness-mm", "4", "--desired-doc-mm", "-1", *FAST], "radial_depth_mm"),
        (["plan", "model", "--thickness-mm", "1", *FAST], "less than the wall thickness"),
        (["plan", "model", "--thickness-mm", "4", "--material", "7075-T6", *FAST], "unknown material"),
        (["plan", "data-driven", "--error-mm", "0.2", "--out-path", "x.path"], "--out-path needs --path"),
        (
            ["plan", "model", "--thickness-mm", "4", "--dial-mm", "0.01", "0", "-0.01", *FAST],
            "one reading per flute",
        ),
        (
            [
                "plan",
                "model",
                "--thickness-mm",
                "4",
                "--dial-mm",
                "0.01",
                "0",
                "-0.01",
                "0",
                "--runout-mm",
                "0.01",
            ],
            "not both",
        ),
        (["plan", "model", "--thickness-mm", "4", "--dial-mm", "2", "0", "0", "0", *FAST], "dial_mm[0]"),
        (["plan", "model", "--thickness-mm", "4", "--planing-path", "p.path", *FAST], "--planing-path needs"),
        (
            ["plan", "model", "--thickness-mm", "4", "--recipe", "thesis", "--planing-path", "p.path", *FAST],
            "--planing-path belongs to the predictive recipe",
        ),
    ],
)
def test_bad_input_exits_2_with_one_line(
    argv: list[str], needle: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert "Traceback" not in err and err.count("\n") == 1


def test_malformed_point_cloud_exits_2_naming_file_and_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z\n" + "1,2,3\n" * 11 + "1,oops,3\n")
    assert main(["plan", "measure", "--planed", str(bad), "--milled", str(EX / "milled-4mm.csv")]) == 2
    assert f"{bad}:13: field 'y'" in capsys.readouterr().err


def test_the_dial_readings_give_the_plan_its_runout(tmp_path: Path) -> None:
    # A 15 µm runout toward flute 1 as a dial reads it: the report's tool carries it.
    report = tmp_path / "r.json"
    argv = ["plan", "model", "--thickness-mm", "4", "--report", str(report), *FAST]
    assert main([*argv, "--dial-mm", "0.0", "0.015", "0.0", "-0.015"]) == 0
    tool = json.loads(report.read_text())["tool"]
    assert tool["runout_mm"] == pytest.approx(0.015) and tool["runout_phase_deg"] == pytest.approx(90.0)
