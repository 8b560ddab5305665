"""The cell's own compliance: what bends in the cell that is not the plate (thesis eq. 3.1).

The thesis writes the part error as the sum of work, fixture, part and tool terms (eq. 3.1); its FE
model knows only the plate, clamped rigidly.  This is a lumped model of the rest, with two
parameters a user can fit from one measured cut (``rtctl plan calibrate-cell``):

* ``vise_rad_per_n_mm``: the vise jaws turn the whole wall about the clamp line by ``M c_v`` under
  the cutting moment ``M`` (N·mm) about that line, so a height ``z`` above the jaws moves back by
  ``z M c_v``: a rank-one influence ``z_k z_j c_v`` between load height ``j`` and height ``k``.
* ``translational_mm_per_n``: tool, spindle and anything else the tracker does not see (the T-Mac
  probe sits on the spindle) give way by ``F c_t`` at every height: an influence ``c_t`` everywhere.

Both add to the plate's FE influence matrix (springs in series move the cut at every height).

>>> c = CellCompliance(vise_rad_per_n_mm=2e-6, translational_mm_per_n=1e-5)
>>> g = c.influence_mm_n(np.array([10.0, 45.0]))
>>> [[round(float(v), 7) for v in row] for row in g]
[[0.00021, 0.00091], [0.00091, 0.00406]]

File format (``rtctl-cell/2``, TOML; written by ``calibrate-cell``, read by ``plan model --cell``
and ``calibrate-cell --prior``; ``rtctl-cell/1``, the same without ``covariance``, ``[model_form]``
and ``[[cuts]]``, is still read)::

    format = "rtctl-cell/2"
    vise_rad_per_n_mm = 1.8e-06
    translational_mm_per_n = 2.0e-05
    # of (vise_rad_per_n_mm, translational_mm_per_n), in their units squared
    covariance = [[1.0e-15, -2.0e-14], [-2.0e-14, 4.0e-12]]
    [model_form]              # the model-form term of every interval (rtctl.compensation.uncertainty)
    sigma_mm = 0.0128
    dof = 3.0
    source = "prior: ..."
    [plate]                   # the fixture they hold for: plan model refuses another
    height_mm = 45.0
    width_mm = 50.0
    material = "6061-T6-thesis"
    coefficients = "243.77/113.5/7.53/7.83"   # the force set the cell was fitted with
    [fit]                     # optional: how the values were found (free-form, reported back)
    thickness_mm = 6.0
    [[cuts]]                  # every cut the cell was fitted on (uncertainty.CutRecord)
    thickness_mm = 6.0
    ...
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rtctl.compensation.uncertainty import PRIOR, CutRecord, ModelForm, track_record
from rtctl.errors import InputError

FloatArray = NDArray[np.float64]
FORMAT = "rtctl-cell/2"
FORMATS = ("rtctl-cell/1", FORMAT)
# Beyond these the "cell" is not a machine tool fixture any more (a 1e-3 rad per N·mm vise turns a
# 45 mm wall 8 mm under 170 N); such a value is a unit mistake, refused rather than planned on.
MAX_VISE_RAD_PER_N_MM = 1e-4
MAX_TRANSLATIONAL_MM_PER_N = 1e-2
PLATE_KEYS = {"height_mm": float, "width_mm": float, "material": str, "coefficients": str}
Covariance = tuple[tuple[float, float], tuple[float, float]]
PARAMS = ("vise_rad_per_n_mm", "translational_mm_per_n")
# Typical sizes: fits and finite differences work in these units, where both are of order one.
PARAM_SCALE = {"vise_rad_per_n_mm": 1e-6, "translational_mm_per_n": 1e-3}


def coefficients_id(ktc: float, krc: float, kte: float, kre: float) -> str:
    """The force set a cell was fitted with, as ``[plate] coefficients`` records it: the four
    coefficients of the wall's force (a cell's translational term absorbs a force set's error, so it
    holds for that set only).

    >>> coefficients_id(243.77, 113.5, 7.53, 7.83)
    '243.77/113.5/7.53/7.83'
    """
    return "/".join(f"{v:.6g}" for v in (ktc, krc, kte, kre))


@dataclass(frozen=True)
class CellCompliance:
    """Lumped compliance of the cell beyond the plate (see the module docstring)."""

    vise_rad_per_n_mm: float = 0.0
    translational_mm_per_n: float = 0.0
    plate: dict[str, Any] = field(default_factory=dict)  # the fixture it was fitted on
    fit: dict[str, Any] = field(default_factory=dict)  # provenance and uncertainty of the fit
    source: str = "<memory>"
    covariance: Covariance | None = None  # of (vise, translational); None: not known (cell/1)
    model_form: ModelForm = PRIOR
    cuts: tuple[CutRecord, ...] = ()

    def __post_init__(self) -> None:
        for name, hi in (
            ("vise_rad_per_n_mm", MAX_VISE_RAD_PER_N_MM),
            ("translational_mm_per_n", MAX_TRANSLATIONAL_MM_PER_N),
        ):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)):
                raise InputError("must be a finite number", source=self.source, field=name, value=v)
            if v < 0 or v > hi:
                raise InputError(
                    f"non-physical: a compliance must be in [0, {hi:g}]",
                    source=self.source,
                    field=name,
                    value=v,
                )

    def params(self) -> tuple[float, float]:
        return (self.vise_rad_per_n_mm, self.translational_mm_per_n)

    def influence_mm_n(self, z_part_mm: FloatArray) -> FloatArray:
        """(nz, nz) deflection at height k per N at height j; heights from the vise jaws (mm)."""
        z = np.asarray(z_part_mm, float)
        return np.outer(z, z) * self.vise_rad_per_n_mm + self.translational_mm_per_n

    @property
    def is_rigid(self) -> bool:
        return self.vise_rad_per_n_mm == 0.0 and self.translational_mm_per_n == 0.0

    def check_plate(
        self, height_mm: float, width_mm: float, material: str, coefficients: str | None = None
    ) -> None:
        """Refuse a plan on a fixture other than the one the cell was fitted on: the vise term is a
        rotation about *that* clamp line; and with another force set than the fit's."""
        want: dict[str, float | str] = {"height_mm": height_mm, "width_mm": width_mm, "material": material}
        if coefficients is not None:
            want["coefficients"] = coefficients
        for key, v in want.items():
            have = self.plate.get(key)
            if have is None:
                continue
            same = have == v if isinstance(v, str) else abs(float(have) - v) < 1e-6
            if not same:
                raise InputError(
                    f"the cell was fitted on a plate with {key} = {have!r}, this plan is for {v!r}: "
                    + (
                        "plan with the coefficients the cell was fitted with (--coefficients), or "
                        "calibrate the cell again with these"
                        if key == "coefficients"
                        else "calibrate the cell on this fixture"
                    ),
                    source=self.source,
                    field=f"plate.{key}",
                    value=have,
                )

    def as_dict(self) -> dict[str, Any]:
        return {
            "vise_rad_per_n_mm": self.vise_rad_per_n_mm,
            "translational_mm_per_n": self.translational_mm_per_n,
            "covariance": None if self.covariance is None else [list(r) for r in self.covariance],
            "model_form": self.model_form.as_dict(),
            "plate": dict(self.plate),
            "fit": dict(self.fit),
            "cuts": [c.as_dict() for c in self.cuts],
            "source": self.source,
        }


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to a cell file")


def format_cell(cell: CellCompliance) -> str:
    lines = [
        "# rtctl cell compliance (rtctl plan calibrate-cell): what bends that is not the plate",
        f'format = "{FORMAT}"',
        f"vise_rad_per_n_mm = {cell.vise_rad_per_n_mm!r}  # wall rotation about the jaws per N·mm",
        f"translational_mm_per_n = {cell.translational_mm_per_n!r}  # tool/spindle give per N",
    ]
    if cell.covariance is not None:
        lines.append("# of (vise_rad_per_n_mm, translational_mm_per_n), in their units squared")
        lines.append(f"covariance = {_toml_value([list(r) for r in cell.covariance])}")
    sections: list[tuple[str, dict[str, Any]]] = [
        ("model_form", cell.model_form.as_dict()),
        ("plate", cell.plate),
        ("fit", cell.fit),
    ]
    for section, values in sections:
        if values:
            lines.append(f"[{section}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in values.items() if v is not None]
    for c in cell.cuts:
        lines.append("[[cuts]]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in c.as_dict().items() if v is not None]
    return "\n".join(lines) + "\n"


def save_cell(cell: CellCompliance, file: Path | str) -> None:
    """Write atomically (a temp file renamed): a failed write leaves no half file."""
    file = Path(file)
    tmp = file.with_name(file.name + ".tmp")
    tmp.write_text(format_cell(cell), encoding="utf-8")
    tmp.replace(file)


def _covariance(v: Any, source: str) -> Covariance:
    ok = (
        isinstance(v, list)
        and len(v) == 2
        and all(isinstance(r, list) and len(r) == 2 for r in v)
        and all(isinstance(x, int | float) and math.isfinite(x) for r in v for x in r)
    )
    if not ok:
        raise InputError("must be a 2 x 2 array of numbers", source=source, field="covariance", value=v)
    m = np.array(v, float)
    scale = np.sqrt(np.abs(np.diag(m))) + 1e-300
    if (
        not np.allclose(m, m.T, rtol=1e-9, atol=0.0)
        or np.any(np.diag(m) < 0)
        or np.linalg.eigvalsh(m / np.outer(scale, scale)).min() < -1e-9
    ):
        raise InputError(
            "must be symmetric and positive semi-definite (a covariance)", source=source, field="covariance"
        )
    return ((float(m[0, 0]), float(m[0, 1])), (float(m[1, 0]), float(m[1, 1])))


def _model_form(v: Any, source: str) -> ModelForm:
    if not isinstance(v, dict):
        raise InputError("[model_form] must be a table", source=source, field="model_form")
    unknown = sorted(set(v) - {"sigma_mm", "dof", "n_cuts", "source"})
    if unknown:
        raise InputError("unknown key", source=source, field=f"model_form.{unknown[0]}")
    for k, lo in (("sigma_mm", 0.0), ("dof", 1e-9)):
        x = v.get(k)
        if not (isinstance(x, int | float) and math.isfinite(x) and x >= lo):
            raise InputError(f"must be a number >= {lo:g}", source=source, field=f"model_form.{k}", value=x)
    return ModelForm(float(v["sigma_mm"]), float(v["dof"]), int(v.get("n_cuts", 0)), str(v.get("source", "")))


def _cuts(v: Any, source: str) -> tuple[CutRecord, ...]:
    if not isinstance(v, list):
        raise InputError("[[cuts]] must be an array of tables", source=source, field="cuts")
    out = []
    for i, d in enumerate(v):
        try:
            out.append(CutRecord.from_dict(d))
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise InputError(f"cut {i + 1} is malformed: {exc!r}", source=source, field="cuts") from None
    return tuple(out)


def parse_cell(text: str, source: str = "<text>") -> CellCompliance:
    """A cell file; unknown keys, a wrong format line and non-physical values are InputErrors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", source=source) from exc
    fmt = data.pop("format", None)
    if fmt not in FORMATS:
        raise InputError(
            f'expected format = "{FORMAT}" (or "{FORMATS[0]}")', source=source, field="format", value=fmt
        )
    plate = data.pop("plate", {})
    fit = data.pop("fit", {})
    extra: dict[str, Any] = {}
    if fmt == FORMAT:
        if "covariance" in data:
            extra["covariance"] = _covariance(data.pop("covariance"), source)
        if "model_form" in data:
            extra["model_form"] = _model_form(data.pop("model_form"), source)
        if "cuts" in data:
            extra["cuts"] = _cuts(data.pop("cuts"), source)
    known = {"vise_rad_per_n_mm", "translational_mm_per_n"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(f"unknown key (known: {', '.join(sorted(known))})", source=source, field=unknown[0])
    missing = sorted(known - set(data))
    if missing:
        raise InputError("missing key", source=source, field=missing[0])
    if not isinstance(plate, dict) or not isinstance(fit, dict):
        raise InputError("[plate] and [fit] must be tables", source=source, field="plate/fit")
    for k, v in plate.items():
        kind = PLATE_KEYS.get(k)
        if kind is None:
            raise InputError(
                f"unknown key (known: {', '.join(PLATE_KEYS)})", source=source, field=f"plate.{k}", value=v
            )
        if kind is float and not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise InputError("must be a number > 0", source=source, field=f"plate.{k}", value=v)
        if kind is str and not isinstance(v, str):
            raise InputError("must be a string", source=source, field=f"plate.{k}", value=v)
    return CellCompliance(
        vise_rad_per_n_mm=data["vise_rad_per_n_mm"],
        translational_mm_per_n=data["translational_mm_per_n"],
        plate=plate,
        fit=fit,
        source=source,
        **extra,
    )


def load_cell(file: Path | str) -> CellCompliance:
    file = Path(file)
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", source=str(file)) from exc
    return parse_cell(text, source=str(file))


def cell_track_record(cell: CellCompliance) -> dict[str, Any]:
    """How the cell's 90 % intervals did on its own cuts (:func:`uncertainty.track_record`)."""
    scale = (PARAM_SCALE[PARAMS[0]], PARAM_SCALE[PARAMS[1]])
    return track_record(list(cell.cuts), scale, cell.model_form)
