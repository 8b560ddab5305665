"""The fast physics mode (sim/fastcell.py): the real-time cell's part, stepped along the path.

Until sim/cells.py (the drawn cell, another branch) is merged, a local shim stands in for it: a
dict of the ``scan.*`` and ``variability.*`` keys as the truth, and today's PartModel on a synthetic
wall (an influence ~ z_k z_j / t³, as tests/unit/sim/test_cut_part.py uses) as ``build_part``, so
these tests take a second or two.  The agreement with the real-time cell itself is measured by
``rtctl bench fastmode``.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

from rtctl.examples import thesis_cut_path
from rtctl.path import ToolPath
from rtctl.sim.fastcell import STEP_MM, FastCell, LoopResidual, robot_compliance_mm_n
from rtctl.sim.forcelaw import MeanForceTable
from rtctl.sim.part import PartModel, PartSpec, straight_pass
from rtctl.sim.scan import ScanErrors

_FORCES: list[MeanForceTable] = []


def truth(**variability: float) -> dict[str, float]:
    t = {f"scan.{k}": 0.0 for k in ScanErrors.__dataclass_fields__ if k != "pitch_mm"}
    t["scan.noise_mm"] = 0.01
    for k in (
        "robot_repeatability_mm",
        "tracker_noise_mm",
        "spindle_growth_mm_per_cut",
        "spindle_growth_max_mm",
    ):
        t[f"variability.{k}"] = variability.get(k, 0.0)
    return t


def build_part(
    _truth: object, thickness_mm: float, *, cache_dir: object = None, time_scale: float = 1.0, seed: int = 0
) -> PartModel:
    """The shim of rtctl.sim.cells.build_part: today's part on a synthetic wall."""
    z = 10.0 + np.arange(15) * 2.5  # the twin grid's 15 heights over the cut (part frame)
    k = 0.2 / 170.0 / 45.0**2 * (4.0 / thickness_mm) ** 3
    infl = np.broadcast_to(k * np.outer(z, z), (11, 15, 15)).copy()
    grid = types.SimpleNamespace(x_mm=np.linspace(0.0, 50.0, 11), z_mm=z, influence_mm_n=infl)
    spec = PartSpec(thickness_mm=thickness_mm, stock_mm=0.15, time_scale=time_scale, seed=seed)
    p = PartModel(spec, grid, _FORCES[0] if _FORCES else None)  # type: ignore[arg-type]
    _FORCES[:] = [p.forces]
    return p


def cell(t: dict[str, float], **kw: object) -> FastCell:
    return FastCell(t, 4.0, seed=3, build_part=build_part, **kw)  # type: ignore[arg-type]


def planed_and_cut(fc: FastCell) -> np.ndarray:
    fc.reset()
    fc.planing_pass()
    fc.snapshot("planed")
    fc.run(thesis_cut_path(1.0))
    return fc.part.snapshot()


def test_uncompensated_cut_is_straight_pass_with_variability_off() -> None:
    # Same physics: without the loop model FastCell is the part stepped along the commanded path.
    fc = cell(truth(), loop=False)
    face = planed_and_cut(fc)
    p = build_part(None, 4.0, seed=3)
    straight_pass(p, -12.7, tip_z_mm=810.0, feed_mm_min=41.0, step_cycles=18)
    planed = p.snapshot()
    p.restore(planed)  # the wall at rest, the column tracker cleared (as the demo's restore)
    straight_pass(p, -11.7, tip_z_mm=810.0, feed_mm_min=82.0, step_cycles=9)
    band = fc.part.rows_z_mm >= 810.0
    cols = (fc.part.cols_x_mm > 1502.0) & (fc.part.cols_x_mm < 1548.0)
    diff = (face - p.snapshot())[cols][:, band]
    assert np.abs(diff).max() < 0.003
    assert abs(diff.mean()) < 0.001
    assert np.abs(planed - fc._snapshots["planed"])[cols][:, band].max() < 0.003


def test_the_loop_takes_out_the_robots_deflection() -> None:
    c = robot_compliance_mm_n()
    assert 1e-3 < c[1, 1] < 3e-3  # the KR500 model: ~0.3 mm under the cut's 170 N
    loop = LoopResidual()
    d = np.array([0.0, -0.3, 0.0])
    first = loop.step(d, 1)
    assert first[1] == pytest.approx(-0.3)  # a step of force: all of it at first
    for _ in range(100):  # 100 x 5 cycles = 2 s
        r = loop.step(d, 5)
    assert abs(r[1]) < 1e-3  # the PID's integral holds it out
    a, b = LoopResidual(), LoopResidual()
    for _ in range(3):  # a step of n cycles is n single cycles
        ra = a.step(d, 7)
        rb = [b.step(d, 1) for _ in range(7)][-1]
        assert np.allclose(ra, rb, atol=1e-12)
    # With the loop the error is that of the plain commanded path at the programmed feed, within
    # a few µm (the force changes slowly; the drawn arm, 0.85x the model's stiffness at the
    # centre, deflects ~0.35 mm); a quick run's transients are larger.
    e = {}
    for loop_on in (False, True):
        fc = cell(truth(), loop=loop_on)
        face = planed_and_cut(fc)
        e[loop_on] = float(face[:, fc.part.rows_z_mm >= 812.0].mean())
    assert abs(e[True] - e[False]) < 0.005


def test_two_cuts_differ_by_the_drawn_variability() -> None:
    rep = 0.01
    fc = cell(truth(robot_repeatability_mm=rep), loop=False)
    fc.reset()
    fc.planing_pass()
    fc.snapshot("planed")
    faces = []
    for _ in range(2):
        fc.restore("planed")
        fc.run(thesis_cut_path(1.0))
        faces.append(fc.part.snapshot())
    band = fc.part.rows_z_mm >= 812.0
    cols = (fc.part.cols_x_mm > 1502.0) & (fc.part.cols_x_mm < 1548.0)
    d = (faces[0] - faces[1])[cols][:, band]
    # Each cut's residual is 1 sigma = rep along the normal; two independent draws differ by
    # sqrt(2) rep at a point (the wall gives a little of it back: a deeper cut bends it more).
    assert 0.3 * rep < float(np.sqrt(np.mean(d**2))) < 3.0 * rep
    # And not at all with the variability off.
    off = cell(truth(), loop=False)
    off.reset()
    off.planing_pass()
    off.snapshot("planed")
    again = []
    for _ in range(2):
        off.restore("planed")
        off.run(thesis_cut_path(1.0))
        again.append(off.part.snapshot())
    assert np.array_equal(again[0], again[1])


def test_the_spindle_growth_shows_in_the_second_cut() -> None:
    fc = cell(truth(spindle_growth_mm_per_cut=0.01, spindle_growth_max_mm=0.03), loop=False)
    fc.reset()
    fc.planing_pass()  # cut 1: cold
    fc.snapshot("planed")
    means = []
    for _ in range(2):
        fc.restore("planed")
        fc.run(thesis_cut_path(1.0))
        means.append(float(fc.part.snapshot()[:, fc.part.rows_z_mm >= 812.0].mean()))
    grown = fc.variability.thermal_mm[1]
    # Between the 2nd and 3rd cut the tool moved by the growth's increment along the normal; the
    # face follows most of it (a 4 mm wall gives back a little).
    step = grown - np.sign(grown) * 0.03 * (1 - np.exp(-1 / 3))
    assert abs(step) > 0.003
    assert means[1] - means[0] == pytest.approx(step, rel=0.4)


def test_a_cut_is_bounded_in_steps_and_scans_honestly() -> None:
    fc = cell(truth())
    fc.reset()
    fc.run(thesis_cut_path(1.0))
    path_mm = thesis_cut_path(1.0).length_mm
    # One step per STEP_MM of travel (whole 4 ms cycles): 90 mm at 82 mm/min in < 2000 steps,
    # against the real-time cell's 16 500 cycles.
    assert fc.steps <= path_mm / STEP_MM * 1.15 + 2
    quick = cell(truth(), feed_scale=12.0)
    quick.run(thesis_cut_path(1.0))
    assert quick.steps <= path_mm / (82.0 * 12 / 60 * 0.004) + 2  # one cycle a step at 12x
    pts = fc.scan("milled")
    assert pts[:, 2].min() < fc.part.spec.vise_z_mm + 1.0  # the whole face, the raw band too
    assert np.array_equal(pts, fc.scan("milled")) and not np.array_equal(pts, fc.scan("other"))
    # The raw band below the cut is the same in a scan of the plate before and after: what
    # registers the milled scan onto the planed one.
    fc.snapshot("cut")
    fc.reset()
    raw = fc.scan("raw", surface="current")
    for a in (raw, pts):
        assert np.isin(True, a[:, 2] < 808.0)
    below = [float(np.median(a[a[:, 2] < 808.0, 1])) for a in (raw, pts)]
    above = [float(np.median(a[a[:, 2] > 815.0, 1])) for a in (raw, pts)]
    assert below[0] == pytest.approx(below[1], abs=0.01)
    assert 0.5 < above[1] - above[0] < 1.15  # stock + the cut's depth, less what the wall gave
    with pytest.raises(Exception, match="no snapshot"):
        fc.restore("planed")


@pytest.mark.slow  # three cuts and the twin's robot model, ~2.5 s
def test_without_the_tracker_the_cut_carries_the_robots_error_and_the_arms_deflection() -> None:
    # Open loop (a cut without the tracker) the tool is where the twin's robot puts it: off by its
    # kinematic error at the cut and by the arm's whole deflection under the force, which the
    # loop otherwise takes out.  Told a path moved by the opposite of both, it cuts the face the
    # tracker-guided cut does.
    def face(path: ToolPath, tracker: bool) -> tuple[FastCell, float]:
        fc = cell(truth(), loop=True)
        fc.reset()
        fc.planing_pass()
        fc.snapshot("planed")
        fc.run(path, tracker=tracker)
        band = fc.part.rows_z_mm >= 812.0
        cols = (fc.part.cols_x_mm > 1510.0) & (fc.part.cols_x_mm < 1540.0)
        return fc, float(fc.part.snapshot()[cols][:, band].mean())

    nominal = thesis_cut_path(1.0)
    guided, e_guided = face(nominal, True)
    seen = guided.arm_deflection_seen_mm((1510.0, 1540.0), np.random.default_rng(0))
    assert guided.open_loop is not None
    kin, _ = guided.open_loop.at(np.array([[1525.0, nominal.points_mm_deg[0, 1], 810.0, 0.0, 0.0, 180.0]]))
    assert -1.0 < seen[1] < -0.1  # the arm pushed off the wall, ~0.3 mm
    shift = kin[0] + seen
    assert abs(shift[1]) > 0.1  # the robot's error at the cut is not small
    _, e_plain = face(nominal, False)
    assert abs(e_plain - e_guided) > 0.1  # open loop, uncompensated: the face is far off
    moved = ToolPath(nominal.points_mm_deg, nominal.feed_mm_min, np.array([*(-shift), 0.0, 0.0, 0.0]))
    _, e_moved = face(moved, False)
    assert e_moved == pytest.approx(e_guided, abs=0.02)
