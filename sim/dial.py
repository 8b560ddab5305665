"""A dial test indicator on the drawn cell's end mill (``rtctl sim dial``): what a user reads on each
flute's tip, the tool turned by hand in the spindle, to measure its runout.

The readings are each flute's radius about the spindle axis (sim/forcelaw.py, ``Cutter``) less
their mean, plus the reading's own error (``tool.dial_error_mm`` of sim/cells.toml, 1σ per flute).
Flute ``k`` is numbered as the twin numbers them: flute ``k + 1`` is one pitch ahead in the cut.
The planner takes them as ``rtctl plan ... --dial-mm``; the twin's runout itself stays hidden.
"""

from __future__ import annotations

import argparse
import sys
import zlib

import numpy as np

from rtctl.errors import RtctlError
from rtctl.sim.cells import CellTruth, cutter


def dial_readings_mm(truth: CellTruth, flutes: int = 4) -> list[float]:
    """One reading per flute, in mm (module docstring)."""
    r = cutter(truth, flutes=flutes).flute_radii_mm()
    rng = np.random.default_rng([truth.seed & 0xFFFFFFFF, zlib.crc32(b"tool.dial")])  # its own draws
    noise = rng.normal(0.0, truth["tool.dial_error_mm"], flutes)
    return [float(v) for v in (r - r.mean() + noise)]


def main(argv: list[str] | None = None) -> int:
    from rtctl.sim.cut import add_cell_choice, cell_truth

    p = argparse.ArgumentParser(
        prog="rtctl sim dial",
        description="Print a dial test indicator's reading on each flute of a drawn cell's end mill (mm), "
        "as `rtctl plan ... --dial-mm` takes them.",
    )
    add_cell_choice(p)
    args = p.parse_args(argv)
    try:
        readings = dial_readings_mm(cell_truth(args))
    except RtctlError as exc:
        print(f"rtctl sim dial: {exc}", file=sys.stderr)
        return 2
    print(" ".join(f"{v:+.4f}" for v in readings))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
