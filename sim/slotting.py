"""``rtctl sim slotting``: the mean forces a dynamometer test series gives for a drawn cell.

The thesis calibrated its force model from full-immersion slots (§4.2, table 4.1): a 2-flute
19.05 mm 30° helix TiN-coated HSS end mill, 1.27 mm deep, in 6061-T6 on a CNC mill, forces on a
Kistler 9275B dynamometer, at 1000, 2000 and 2500 rpm with four feeds each (0.64-10.58 mm/s: the same
four feeds per tooth, 0.019-0.127 mm, at every speed).  This writes the series the drawn cell would
give: the twin's own force law (sim/forcelaw.py) with the cell's coefficients and runout, and a
dynamometer's errors, in the mean-force CSV ``rtctl plan calibrate --forces`` reads
(``rtctl.compensation.calibration.load_mean_forces``: header ``feed_per_tooth_mm,fx_n,fy_n,fz_n``,
``#`` comments).  The twin's law has no speed term, so the three speeds differ by the noise only.

Measurement errors, per series (one dynamometer, one set-up) and per test:

* gain error of each axis, uniform ±0.5 % of the reading, and crosstalk from each other axis, uniform
  ±1 %: inside the ≤ ±1 % FSO linearity and ≤ ±2 % crosstalk Kistler specifies for its multicomponent
  milling dynamometers (type 9257B's data sheet as recalled, not re-checked here; the 9275B's own
  sheet was not at hand);
* per test, 2 % (1σ) of each mean: the scatter of repeated slots (material, the tool's wear, the
  revolution-to-revolution runout) — an assumption, the thesis gives no repeats; and a 0.3 N (1σ)
  drift of the charge amplifier's zero over a test (assumption).
"""

from __future__ import annotations

import argparse
import sys
import zlib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rtctl.errors import RtctlError
from rtctl.sim.cells import CellTruth, force_law
from rtctl.sim.forcelaw import Cutter, slot_mean_forces_n

FloatArray = NDArray[np.float64]

# Thesis table 4.1: feed rate (mm/s) at each spindle speed (rpm).
THESIS_SERIES_MM_S: dict[float, tuple[float, ...]] = {
    1000.0: (0.64, 1.69, 2.96, 4.23),
    2000.0: (1.27, 3.39, 5.93, 8.47),
    2500.0: (1.59, 4.23, 7.41, 10.58),
}
SLOT_TOOL = {"diameter_mm": 19.05, "flutes": 2, "helix_deg": 30.0}
SLOT_DEPTH_MM = 1.27
GAIN_ERROR = 0.005
CROSSTALK = 0.01
SCATTER = 0.02
ZERO_DRIFT_N = 0.3


def slot_tests(
    truth: CellTruth,
    *,
    series_mm_s: dict[float, tuple[float, ...]] | None = None,
    axial_depth_mm: float = SLOT_DEPTH_MM,
    noise: bool = True,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(rpm (n,), feed per tooth (n,), measured mean forces (n, 3)) of the series for this cell."""
    series = series_mm_s or THESIS_SERIES_MM_S
    law = force_law(truth)
    tool = Cutter(
        **SLOT_TOOL,  # type: ignore[arg-type]
        runout_mm=truth["tool.runout_mm"],
        runout_phase_deg=truth["tool.runout_phase_deg"],
    )
    rpm, feeds = [], []
    for n, fs in series.items():
        for f in fs:
            rpm.append(n)
            feeds.append(f * 60.0 / (n * tool.flutes))
    c = np.array(feeds)
    forces = np.array([slot_mean_forces_n(law, tool, axial_depth_mm, float(ci)) for ci in c])
    if noise:
        rng = np.random.default_rng([truth.seed & 0xFFFFFFFF, zlib.crc32(b"dynamometer")])
        mix = np.eye(3) + rng.uniform(-CROSSTALK, CROSSTALK, (3, 3)) * (1 - np.eye(3))
        mix += np.diag(rng.uniform(-GAIN_ERROR, GAIN_ERROR, 3))
        forces = forces @ mix.T
        forces = forces * (1.0 + rng.normal(0.0, SCATTER, forces.shape))
        forces = forces + rng.normal(0.0, ZERO_DRIFT_N, forces.shape)
    return np.array(rpm), c, forces


def write_series(truth: CellTruth, file: Path, *, noise: bool = True) -> Path:
    rpm, c, f = slot_tests(truth, noise=noise)
    lines = [
        f"# rtctl sim slotting: the twin's cell seed {truth.seed}"
        f" (ideal groups: {', '.join(truth.ideal) or 'none'})",
        f"# full slots {SLOT_DEPTH_MM} mm deep, {SLOT_TOOL['flutes']}-flute {SLOT_TOOL['diameter_mm']} mm "
        f"{SLOT_TOOL['helix_deg']:g} deg helix HSS end mill, 6061-T6 (thesis table 4.1)",
        "# mean forces on the tool over whole revolutions, dynamometer frame (x feed), N;"
        f" {'with' if noise else 'without'} the dynamometer's errors",
        "# rpm of each row, in order: " + " ".join(f"{r:g}" for r in rpm),
        "feed_per_tooth_mm,fx_n,fy_n,fz_n",
    ]
    lines += [f"{ci:.6f},{fx:.3f},{fy:.3f},{fz:.3f}" for ci, (fx, fy, fz) in zip(c, f, strict=True)]
    file.parent.mkdir(parents=True, exist_ok=True)
    tmp = file.with_name(file.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    tmp.replace(file)
    return file


def main(argv: list[str] | None = None) -> int:
    from rtctl.sim.cut import add_cell_choice, cell_truth

    p = argparse.ArgumentParser(
        prog="rtctl sim slotting",
        description="Write the mean-force CSV of a slotting test series (thesis table 4.1) on a drawn cell.",
    )
    add_cell_choice(p)
    p.add_argument("--out", type=Path, required=True, help="the CSV to write")
    p.add_argument("--no-noise", action="store_true", help="the law's means without the dynamometer's errors")
    args = p.parse_args(argv)
    try:
        truth = cell_truth(args)
        out = write_series(truth, args.out, noise=not args.no_noise)
    except RtctlError as exc:
        print(f"rtctl sim slotting: {exc}", file=sys.stderr)
        return 2
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
