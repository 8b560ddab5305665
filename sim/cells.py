"""A true cell is a draw: a seed and the committed ranges of sim/cells.toml give every value of the
twin's physics the planner does not know (forces, tool, fixture, holder, plate, scan, variability).

The drawn truth goes into a run's output for the report; the planner never reads it.  Draws are
deterministic: each value from its own generator seeded by (seed, its key), so adding a key does not
move the others; a plate's values by (seed, key, nominal thickness), one plate per thickness.
``CellTruth.without(group)`` switches a group to its ideal values for ablations (what ideal means
per group: sim/cells.toml's ``ideal`` of each key, docs/twin.md).
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.errors import InputError
from rtctl.sim.cell_ranges import GROUPS, Range, bad_input, load_ranges
from rtctl.sim.fixture import Fixture, Holder
from rtctl.sim.forcelaw import Cutter, KienzleLaw
from rtctl.sim.part import NOMINAL_HEIGHT_MM, NOMINAL_TOP_Z_MM, PartModel, PartSpec, WallGrid

TRUTH_FORMAT = "rtctl-cell-truth/1"
# Parts of a group that can be switched off alone: ``without("runout")`` keeps the diameter error.
SUBGROUPS: dict[str, tuple[str, ...]] = {
    "runout": ("tool.runout_mm", "tool.runout_phase_deg"),
    "diameter": ("tool.diameter_error_mm",),
    "seating": ("fixture.seating_rad",),
    "registration": ("scan.registration_mm", "scan.registration_tilt_deg"),
    "thermal": ("variability.spindle_growth_mm_per_cut", "variability.spindle_growth_max_mm"),
    "repeatability": ("variability.robot_repeatability_mm",),
}
PLATES_MM = (6.0, 5.0, 4.0, 3.0)  # the thesis's plates: drawn with the cell, so a saved draw holds them
CENTRE_SEED = -1  # the centre of every range: the median cell, not a draw


def plate_key(key: str, thickness_mm: float) -> str:
    """The key of one plate's value: ``plate.thickness_error_mm@4``."""
    return f"{key}@{thickness_mm:g}"


def _rng(seed: int, key: str) -> np.random.Generator:
    return np.random.default_rng([seed & 0xFFFFFFFF, zlib.crc32(key.encode())])


@dataclass(frozen=True)
class CellTruth:
    """One true cell: ``values["group.name"]`` (per-plate values as ``"group.name@t"``)."""

    seed: int
    values: Mapping[str, float]
    ideal: tuple[str, ...] = ()
    ranges_file: Path | None = field(default=None, compare=False)

    def _ranges(self) -> dict[str, Range]:
        return load_ranges(self.ranges_file)

    def _is_ideal(self, base: str) -> bool:
        group = base.split(".", 1)[0]
        return group in self.ideal or any(base in SUBGROUPS.get(i, ()) for i in self.ideal)

    def __getitem__(self, key: str) -> float:
        base = key.split("@", 1)[0]
        if self._is_ideal(base):
            r = self._ranges().get(base)
            if r is not None and r.ideal is not None:
                return r.ideal
        if key in self.values:
            return float(self.values[key])
        r = self._ranges().get(base)
        if r is None:
            raise KeyError(key)
        if r.per_plate and "@" in key:  # a plate not drawn with the cell: drawn now, by (seed, t)
            return r.centre if self.seed == CENTRE_SEED else r.draw(_rng(self.seed, key))
        raise KeyError(key)

    def plate(self, thickness_mm: float) -> dict[str, float]:
        """This cell's plate of that nominal thickness: ``{name: value}``."""
        return {
            k.split(".", 1)[1]: self[plate_key(k, thickness_mm)]
            for k, r in self._ranges().items()
            if r.per_plate
        }

    def as_dict(self) -> dict[str, Any]:
        groups: dict[str, dict[str, float]] = {}
        for key, v in sorted(self.values.items()):
            g, name = key.split(".", 1)
            groups.setdefault(g, {})[name] = float(v)
        return {"format": TRUTH_FORMAT, "seed": self.seed, "values": groups, "ideal": list(self.ideal)}

    def without(self, *groups: str) -> CellTruth:
        """The same cell with these groups (or the sub-groups of :data:`SUBGROUPS`) ideal."""
        known = GROUPS + tuple(SUBGROUPS)
        for g in groups:
            if g not in known:
                raise InputError(f"unknown group (known: {', '.join(known)})", field="group", value=g)
        return CellTruth(
            self.seed, self.values, tuple(sorted(set(self.ideal) | set(groups))), self.ranges_file
        )


def draw_cell(seed: int, ranges_file: Path | None = None) -> CellTruth:
    """The cell of ``seed``: every range drawn, and the thesis's four plates."""
    ranges = load_ranges(ranges_file)
    values: dict[str, float] = {}
    for key, r in ranges.items():
        keys = [plate_key(key, t) for t in PLATES_MM] if r.per_plate else [key]
        for k in keys:
            values[k] = r.centre if seed == CENTRE_SEED else r.draw(_rng(seed, k))
    return CellTruth(seed, values, (), ranges_file)


def centre_cell(ranges_file: Path | None = None) -> CellTruth:
    """The median cell: every value at its range's centre (nominal plates)."""
    return draw_cell(CENTRE_SEED, ranges_file)


def centre_law(ranges_file: Path | None = None) -> KienzleLaw:
    return force_law(centre_cell(ranges_file))


def save_truth(truth: CellTruth, file: Path) -> None:
    """Write a draw as JSON (a temp file renamed: never half-written)."""
    file.parent.mkdir(parents=True, exist_ok=True)
    tmp = file.with_name(file.name + ".tmp")
    tmp.write_text(json.dumps(truth.as_dict(), indent=2) + "\n", encoding="utf-8")
    tmp.replace(file)


def _is_thickness(text: str) -> bool:
    try:
        return math.isfinite(float(text)) and float(text) > 0
    except ValueError:
        return False


def load_truth(file: Path, ranges_file: Path | None = None) -> CellTruth:
    """A saved draw; every value must be a known key inside its committed range."""
    try:
        doc = json.loads(Path(file).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read the cell draw: {exc}", source=str(file)) from exc
    if not isinstance(doc, dict) or doc.get("format") != TRUTH_FORMAT:
        raise bad_input(
            file, "format", f"must be {TRUTH_FORMAT!r}", doc.get("format") if isinstance(doc, dict) else doc
        )
    seed = doc.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise bad_input(file, "seed", "must be an integer", seed)
    ranges = load_ranges(ranges_file)
    groups = doc.get("values")
    if not isinstance(groups, dict):
        raise bad_input(file, "values", "must be a table of groups")
    values: dict[str, float] = {}
    for g, entries in groups.items():
        if not isinstance(entries, dict):
            raise bad_input(file, f"values.{g}", "must be a table")
        for name, v in entries.items():
            key = f"{g}.{name}"
            base = key.split("@", 1)[0]
            r = ranges.get(base)
            if r is None:
                raise bad_input(file, key, "unknown key (not in the committed ranges)", v)
            if "@" in key and not r.per_plate:
                raise bad_input(file, key, "only plate values carry a thickness", v)
            if "@" in key and not _is_thickness(key.split("@", 1)[1]):
                raise bad_input(file, key, "the thickness after '@' must be a number of mm", v)
            if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                raise bad_input(file, key, "must be a finite number", v)
            if not r.lo <= float(v) <= r.hi:
                raise bad_input(file, key, f"outside the committed range [{r.lo:g}, {r.hi:g}]", v)
            values[key] = float(v)
    missing = [k for k, r in ranges.items() if not r.per_plate and k not in values]
    if missing:
        raise bad_input(file, missing[0], "missing")
    ideal = doc.get("ideal", [])
    known = GROUPS + tuple(SUBGROUPS)
    if not isinstance(ideal, list) or any(i not in known for i in ideal):
        raise bad_input(file, "ideal", f"must be a list of groups among {', '.join(known)}", ideal)
    return CellTruth(seed, values, tuple(ideal), ranges_file)


# ----- the physics of a truth -----
def force_law(truth: CellTruth) -> KienzleLaw:
    t = truth
    return KienzleLaw(
        kc11_n_mm2=t["force.kc11_n_mm2"],
        mc=t["force.mc"],
        kr11_n_mm2=t["force.kr11_n_mm2"],
        mr=t["force.mr"],
        ka11_n_mm2=t["force.ka11_n_mm2"],
        ma=t["force.ma"],
        kte_n_mm=t["force.kte_n_mm"],
        kre_n_mm=t["force.kre_n_mm"],
        kae_n_mm=t["force.kae_n_mm"],
        rub_mm=t["force.rub_mm"],
    )


def cutter(truth: CellTruth, diameter_mm: float = 25.4, flutes: int = 4, helix_deg: float = 30.0) -> Cutter:
    """The cell's end mill (default: the thesis's) with its drawn runout and diameter error."""
    return Cutter(
        diameter_mm=diameter_mm,
        flutes=flutes,
        helix_deg=helix_deg,
        runout_mm=truth["tool.runout_mm"],
        runout_phase_deg=truth["tool.runout_phase_deg"],
        diameter_error_mm=truth["tool.diameter_error_mm"],
    )


def fixture(truth: CellTruth) -> Fixture:
    t = truth
    return Fixture(
        rot_stiffness_nmm_rad=t["fixture.rot_stiffness_nmm_rad"],
        trans_stiffness_n_mm=t["fixture.trans_stiffness_n_mm"],
        clamp_offset_mm=t["fixture.clamp_offset_mm"],
        seating_rad=t["fixture.seating_rad"],
        seating_moment_nmm=t["fixture.seating_moment_nmm"],
        bearing_offset_mm=t["fixture.bearing_offset_mm"],
        twist_scale=t["fixture.twist_scale"],
        clamped_depth_mm=t["fixture.clamped_depth_mm"],
    )


@dataclass(frozen=True)
class ArmTruth:
    """The twin's arm as it is: joint stiffness (N·m/rad, A1..A6) and play (deg per joint)."""

    joint_stiffness_nm_per_rad: tuple[float, ...]
    hysteresis_deg: float


def arm(truth: CellTruth | Mapping[str, float]) -> ArmTruth:
    """The drawn arm: the KR500 model's joint stiffness times the cell's factors."""
    from rtctl.robot.model import KR500_JOINT_STIFFNESS_NM_PER_RAD as NOMINAL

    def value(key: str) -> float:
        try:
            return truth[key]
        except KeyError:  # a draw saved before the [robot] group existed: its centre
            return load_ranges(None)[key].centre

    factors = [value(f"robot.stiffness_factor_a{j}") for j in range(1, 7)]
    return ArmTruth(
        tuple(k * f for k, f in zip(NOMINAL, factors, strict=True)), value("robot.hysteresis_deg")
    )


def holder(truth: CellTruth) -> Holder | None:
    ct, cr = truth["holder.trans_compliance_mm_n"], truth["holder.rot_compliance_rad_nmm"]
    if ct == 0.0 and cr == 0.0:
        return None  # rigid
    return Holder(
        trans_stiffness_n_mm=1.0 / ct if ct > 0 else math.inf,
        rot_stiffness_nmm_rad=1.0 / cr if cr > 0 else math.inf,
        nose_above_tip_mm=truth["holder.nose_above_tip_mm"],
    )


def build_part(
    truth: CellTruth,
    thickness_mm: float,
    *,
    cache_dir: Path | None = None,
    time_scale: float = 1.0,
    seed: int = 0,
    stock_mm: float = 0.15,
    grid: WallGrid | None = None,
) -> PartModel:
    """The twin's part of this cell at a nominal thickness: its wall's FE grid (cached, or ``grid``)
    mapped onto the drawn plate, its force law, tool, vise and holder.  ``seed``: the raw face's
    waviness."""
    from rtctl.sim.twin_grid import cached_twin_grid

    plate = truth.plate(thickness_mm)
    dh = plate["free_height_error_mm"]
    spec = PartSpec(
        thickness_mm=thickness_mm,
        thickness_error_mm=plate["thickness_error_mm"],
        top_z_mm=NOMINAL_TOP_Z_MM + dh,
        height_mm=NOMINAL_HEIGHT_MM + dh,
        free_height_error_mm=dh,
        stock_mm=stock_mm,
        tool=cutter(truth),
        law=force_law(truth),
        time_scale=time_scale,
        fixture=fixture(truth),
        holder=holder(truth),
        seed=seed,
    )
    part = PartModel(spec, grid if grid is not None else cached_twin_grid(thickness_mm, "6061-T6", cache_dir))
    part.truth = truth  # for the scan and the cut-to-cut variability, which read their groups from it
    return part
