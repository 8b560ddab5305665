"""The committed ranges a cell is drawn from (sim/cells.toml): loaded and checked once per file.

Each entry has a distribution (uniform, or a normal truncated to [lo, hi]), its bounds, the value
that stands in when its group is switched off (``ideal``; ``"drawn"``: the drawn value stays) and
its source; a file that lacks any of it is refused, naming the file and the field.
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rtctl.errors import InputError

RANGES_FILE = Path(__file__).with_name("cells.toml")
FORMAT = "rtctl-cells/1"
GROUPS = ("force", "tool", "fixture", "holder", "plate", "scan", "variability", "robot")


@dataclass(frozen=True)
class Range:
    key: str
    dist: str
    lo: float
    hi: float
    mean: float
    sd: float
    ideal: float | None  # None: "drawn" (the value stays when its group is ideal)
    per_plate: bool
    source: str

    @property
    def centre(self) -> float:
        return self.mean if self.dist == "normal" else 0.5 * (self.lo + self.hi)

    def draw(self, rng: np.random.Generator) -> float:
        if self.dist == "uniform":
            return float(rng.uniform(self.lo, self.hi))
        for _ in range(1000):  # truncated normal by rejection: the bounds are >= 2.5 sd out
            v = float(rng.normal(self.mean, self.sd))
            if self.lo <= v <= self.hi:
                return v
        return self.mean


def bad_input(file: Path, field_name: str, msg: str, value: object = None) -> InputError:
    return InputError(msg, source=str(file), field=field_name, value=value)


def load_ranges(file: Path | None = None) -> dict[str, Range]:
    """The committed ranges, checked: every entry has a distribution, bounds, ideal and source."""
    return dict(_load_ranges(Path(file or RANGES_FILE)))


@functools.lru_cache(maxsize=8)
def _load_ranges(file: Path) -> tuple[tuple[str, Range], ...]:
    try:
        doc = tomllib.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(f"cannot read the cell ranges: {exc}", source=str(file)) from exc
    if doc.get("format") != FORMAT:
        raise bad_input(file, "format", f"must be {FORMAT!r}", doc.get("format"))
    out: dict[str, Range] = {}
    for group in GROUPS:
        entries = doc.get(group)
        if not isinstance(entries, dict) or not entries:
            raise bad_input(file, group, "missing group")
        for name, e in entries.items():
            key = f"{group}.{name}"
            if not isinstance(e, dict):
                raise bad_input(file, key, "must be a table")
            dist = e.get("dist")
            if dist not in ("uniform", "normal"):
                raise bad_input(file, f"{key}.dist", "must be 'uniform' or 'normal'", dist)
            nums = {k: e.get(k) for k in ("lo", "hi") + (("mean", "sd") if dist == "normal" else ())}
            for k, v in nums.items():
                if not isinstance(v, int | float) or not math.isfinite(v):
                    raise bad_input(file, f"{key}.{k}", "must be a finite number", v)
            lo, hi = float(e["lo"]), float(e["hi"])
            if not lo <= hi:
                raise bad_input(file, f"{key}.hi", f"must be >= lo ({lo})", hi)
            ideal = e.get("ideal")
            if not (ideal == "drawn" or (isinstance(ideal, int | float) and math.isfinite(ideal))):
                raise bad_input(file, f"{key}.ideal", "must be a number or 'drawn'", ideal)
            if not isinstance(e.get("source"), str) or not e["source"].strip():
                raise bad_input(file, f"{key}.source", "every range needs its source")
            mean = float(e.get("mean", 0.5 * (lo + hi)))
            out[key] = Range(
                key,
                dist,
                lo,
                hi,
                mean,
                float(e.get("sd", 0.0)),
                None if ideal == "drawn" else float(ideal),
                bool(e.get("per_plate", False)),
                e["source"],
            )
    return tuple(out.items())
