"""A cell is a draw: deterministic per seed, inside the committed ranges, every group switchable to
ideal, a saved draw checked against the ranges; the twin imports nothing of the planner."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from rtctl.errors import InputError
from rtctl.sim import cells
from rtctl.sim.cells import (
    GROUPS,
    PLATES_MM,
    centre_cell,
    centre_law,
    draw_cell,
    force_law,
    load_ranges,
    load_truth,
    save_truth,
)

SIM = Path(cells.__file__).parent


def test_a_draw_is_deterministic_per_seed_and_differs_between_seeds() -> None:
    a, b, c = draw_cell(11), draw_cell(11), draw_cell(12)
    assert a.values == b.values
    assert a.values != c.values
    assert a.plate(3.0) == draw_cell(11).plate(3.0) != a.plate(4.0)  # one plate per thickness
    assert a.plate(5.5) == b.plate(5.5)  # a plate outside the four: drawn by (seed, thickness)


def test_every_drawn_value_lies_inside_its_committed_range() -> None:
    ranges = load_ranges()
    assert {k.split(".")[0] for k in ranges} == set(GROUPS)
    for seed in range(20):
        t = draw_cell(seed)
        for key, r in ranges.items():
            keys = [cells.plate_key(key, p) for p in PLATES_MM] if r.per_plate else [key]
            for k in keys:
                assert r.lo <= t[k] <= r.hi, (seed, k)


def test_the_scan_and_variability_keys_are_the_ones_the_other_models_read() -> None:
    t = draw_cell(0)
    for k in (
        "scan.noise_mm",
        "scan.registration_mm",
        "scan.registration_tilt_deg",
        "scan.outlier_fraction",
        "scan.outlier_mm",
        "scan.lost_edge_mm",
        "variability.robot_repeatability_mm",
        "variability.tracker_noise_mm",
        "variability.spindle_growth_mm_per_cut",
        "variability.spindle_growth_max_mm",
    ):
        assert t[k] >= 0.0
        assert t.without(k.split(".")[0])[k] == 0.0


def test_a_saved_draw_loads_back_the_same_and_is_json(tmp_path: Path) -> None:
    t = draw_cell(4).without("runout")
    f = tmp_path / "cell.json"
    save_truth(t, f)
    assert json.loads(f.read_text())["seed"] == 4
    back = load_truth(f)
    assert back.values == t.values and back.ideal == t.ideal
    assert back["tool.runout_mm"] == 0.0


@pytest.mark.parametrize(
    ("edit", "field", "message"),
    [
        (
            lambda d: d["values"]["fixture"].update(rot_stiffness_nmm_rad=9e9),
            "fixture.rot_stiffness_nmm_rad",
            "range",
        ),
        (lambda d: d["values"]["tool"].update(runout_mm=-0.01), "tool.runout_mm", "range"),
        (lambda d: d["values"]["force"].update(kc11_n_mm2="hard"), "force.kc11_n_mm2", "number"),
        (lambda d: d["values"]["force"].update(mystery=1.0), "force.mystery", "unknown"),
        (lambda d: d["values"]["holder"].pop("nose_above_tip_mm"), "holder.nose_above_tip_mm", "missing"),
        (
            lambda d: d["values"]["plate"].update({"thickness_error_mm@4": 0.3}),
            "plate.thickness_error_mm@4",
            "range",
        ),
        (lambda d: d.update(ideal=["everything"]), "ideal", "groups"),
    ],
)
def test_a_draw_file_outside_the_ranges_is_refused_naming_the_file_and_field(
    tmp_path: Path, edit: object, field: str, message: str
) -> None:
    f = tmp_path / "cell.json"
    save_truth(draw_cell(2), f)
    doc = json.loads(f.read_text())
    edit(doc)  # type: ignore[operator]
    f.write_text(json.dumps(doc))
    with pytest.raises(InputError) as e:
        load_truth(f)
    assert str(f) in str(e.value) and field in str(e.value) and message in str(e.value)


def test_a_ranges_file_without_a_source_is_refused(tmp_path: Path) -> None:
    text = (SIM / "cells.toml").read_text()
    bad = tmp_path / "cells.toml"
    bad.write_text(text.replace('source = "issue 28: runout of 5-20 µm', 'note = "', 1))
    with pytest.raises(InputError, match=r"tool\.runout_mm\.source"):
        draw_cell(0, bad)


def test_without_each_group_sets_what_it_should_and_keeps_the_rest() -> None:
    t = draw_cell(9)
    assert dataclasses.astuple(force_law(t.without("force"))) == pytest.approx(
        dataclasses.astuple(centre_law())
    )
    assert force_law(t).kc11_n_mm2 != pytest.approx(centre_law().kc11_n_mm2)
    r = t.without("runout")
    assert r["tool.runout_mm"] == 0.0 and r["tool.diameter_error_mm"] == t["tool.diameter_error_mm"]
    d = t.without("diameter")
    assert d["tool.diameter_error_mm"] == 0.0 and d["tool.runout_mm"] == t["tool.runout_mm"]
    assert cells.cutter(t.without("tool")).cutting_radius_mm == 12.7
    fx = cells.fixture(t.without("fixture"))
    assert (fx.clamp_offset_mm, fx.seating_rad, fx.twist_scale, fx.bearing_offset_mm) == (0, 0, 0, 0)
    assert fx.rot_stiffness_nmm_rad == t["fixture.rot_stiffness_nmm_rad"]  # the drawn stiffness stays
    assert cells.fixture(t.without("seating")).seating_rad == 0.0
    th = t.without("thermal")
    assert th["variability.spindle_growth_max_mm"] == 0.0
    assert th["variability.robot_repeatability_mm"] == t["variability.robot_repeatability_mm"] > 0.0
    assert cells.fixture(t.without("seating")).clamp_offset_mm == t["fixture.clamp_offset_mm"]
    assert cells.holder(t) is not None and cells.holder(t.without("holder")) is None
    assert t.without("plate").plate(3.0) == {"thickness_error_mm": 0.0, "free_height_error_mm": 0.0}
    assert t.without("plate")["force.mc"] == t["force.mc"]
    with pytest.raises(InputError, match="group"):
        t.without("luck")


def test_the_centre_cell_is_the_middle_of_every_range() -> None:
    c = centre_cell()
    for key, r in load_ranges().items():
        k = cells.plate_key(key, 4.0) if r.per_plate else key
        assert math.isclose(c[k], r.centre)


def test_the_twin_imports_nothing_of_the_planner() -> None:
    for f in sorted(SIM.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            assert not any(n.startswith("rtctl.compensation") for n in names), f.name


def test_the_cell_reports_its_drawn_truth_on_the_control_port(tmp_path: Path) -> None:
    from rtctl.sim.cut import add_cut_arguments, attach_cut_physics
    from rtctl.sim.twin_grid import TwinGrid, save_grid

    x, z = np.linspace(0.0, 50.0, 5), np.linspace(10.0, 45.0, 15)
    infl = np.broadcast_to(1e-6 * np.outer(z, z) / 45.0, (5, 15, 15)).copy()
    grid = save_grid(TwinGrid(x, z, infl, 4.0), tmp_path / "grid.npz")
    p = argparse.ArgumentParser()
    p.add_argument("--seed", type=int, default=0)
    add_cut_arguments(p)
    args = p.parse_args(
        [
            "--part-thickness-mm",
            "4",
            "--part-grid",
            str(grid),
            "--cell-seed",
            "5",
            "--scan-out",
            str(tmp_path),
        ]
    )

    class Robot:
        on_cycle = None

    class World:
        external_force_N = np.zeros(3)

    handlers = attach_cut_physics(Robot(), World(), args)
    state = handlers["part"]({"action": "state"})
    assert state["truth"]["seed"] == 5
    assert state["truth"]["values"]["tool"]["runout_mm"] == pytest.approx(draw_cell(5)["tool.runout_mm"])
    assert state["plate"] == draw_cell(5).plate(4.0)
    assert handlers["scan"]({"name": "s"})["ok"]  # with the cell's drawn scanner noise


@pytest.mark.slow  # the twin's walls: cached, else ~15-60 s each to build
@pytest.mark.parametrize("t", [6.0, 5.0, 4.0, 3.0])
def test_build_part_maps_the_cached_wall_onto_the_drawn_plate(t: float) -> None:
    from rtctl.sim.twin_grid import cached_twin_grid

    truth = draw_cell(1)
    part = cells.build_part(truth, t)
    plate = truth.plate(t)
    assert part.spec.true_thickness_mm == pytest.approx(t + plate["thickness_error_mm"])
    assert part.spec.top_z_mm == pytest.approx(845.0 + plate["free_height_error_mm"])
    nominal = cached_twin_grid(t).influence_mm_n
    ideal = cells.build_part(truth.without("plate", "fixture", "holder", "tool"), t)
    ideal_wall = ideal.influence_mm_n - ideal.cell_influence_mm_n - ideal.tool_influence_mm_n
    assert np.allclose(ideal_wall, nominal)  # a nominal plate: the wall as built
    wall = part.influence_mm_n - part.cell_influence_mm_n - part.tool_influence_mm_n
    scale = (t / (t + plate["thickness_error_mm"])) ** 3 * (part.spec.height_mm / 45.0) ** 3
    assert np.allclose(wall, nominal * scale)
