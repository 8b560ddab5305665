"""The twin's own compliance grid of the wall (sim/plate_fe.py): build once per thickness, keep on disk.

Nothing here reads the planner's FE model: the grid is the twin's own quadratic-tetrahedron model
on its own mesh, positions and heights (docs/twin.md, "What the twin knows that the planner does
not").  Grids are ``.npz`` files named after their inputs and the twin's FE source, so the cell
process loads one in milliseconds after the first build (~1 min per thickness on 2 cores).
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rtctl.compensation.materials import get_material
from rtctl.compensation.tooling import CutConditions, EndMill, engagement
from rtctl.errors import RtctlError
from rtctl.plan_cache import default_cache_dir
from rtctl.sim import plate_fe
from rtctl.sim.plate_fe import BuildTimes, TetMesh, WallGeometry, WallModel

FloatArray = NDArray[np.float64]


@dataclass
class TwinGrid:
    """``influence_mm_n[i, k, j]``: tool at ``x_mm[i]`` (part x from the entry edge), deflection
    (mm, +y away from the tool) at part height ``z_mm[k]`` per N on the band of ``z_mm[j]``."""

    x_mm: FloatArray
    z_mm: FloatArray
    influence_mm_n: FloatArray
    thickness_mm: float
    times: BuildTimes = field(default_factory=BuildTimes)


def build_twin_grid(
    thickness_mm: float,
    *,
    material: str = "6061-T6",
    tool: EndMill | None = None,
    mesh: TetMesh | None = None,
    positions: list[int] | None = None,
) -> TwinGrid:
    """Influence matrices at the twin's tool positions (all, or the indices in ``positions``)."""
    geo = WallGeometry(thickness_mm)
    mat = get_material(material)
    width_mm = engagement(tool or EndMill(), CutConditions()).contact_width_mm
    t0 = time.perf_counter()
    w = WallModel(geo, mesh or TetMesh(), mat.youngs_modulus_mpa, mat.poisson_ratio, width_mm)
    idx = list(range(w.x_mm.size)) if positions is None else positions
    done: dict[int, FloatArray] = {}
    g = []
    for i in idx:
        j = min(i, w.x_mm.size - 2)  # the exit position is held one box short (WallModel)
        if j not in done:
            done[j] = w.influence_mm_n(j)
        g.append(done[j])
    w.times.assemble_s = time.perf_counter() - t0 - w.times.factorize_s
    return TwinGrid(w.x_mm[idx], w.z_mm, np.stack(g), thickness_mm, w.times)


def _source_hash() -> str:
    """The twin's FE and grid code: a cached grid goes stale when either changes."""
    h = hashlib.sha256()
    for f in (Path(plate_fe.__file__), Path(__file__)):
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def grid_file(thickness_mm: float, material: str, cache_dir: Path | None = None) -> Path:
    desc = {"src": _source_hash(), "t": thickness_mm, "material": material, "mesh": asdict(TetMesh())}
    key = hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:16]
    return (cache_dir or default_cache_dir()) / f"twin-wall-{thickness_mm:g}mm-{key}.npz"


def save_grid(grid: TwinGrid, file: Path) -> Path:
    file.parent.mkdir(parents=True, exist_ok=True)
    tmp = file.with_name(file.name + ".tmp.npz")
    np.savez(
        tmp,
        x_mm=grid.x_mm,
        z_mm=grid.z_mm,
        influence_mm_n=grid.influence_mm_n,
        thickness_mm=grid.thickness_mm,
    )
    tmp.replace(file)
    return file


def load_grid(file: Path) -> TwinGrid:
    with np.load(file) as d:
        return TwinGrid(
            np.array(d["x_mm"]), np.array(d["z_mm"]), np.array(d["influence_mm_n"]), float(d["thickness_mm"])
        )


def cached_twin_grid(
    thickness_mm: float, material: str = "6061-T6", cache_dir: Path | None = None
) -> TwinGrid:
    """The twin's wall for this thickness, from the cache or built and cached."""
    return load_grid(ensure_twin_grid(thickness_mm, material, cache_dir))


def ensure_twin_grid(thickness_mm: float, material: str = "6061-T6", cache_dir: Path | None = None) -> Path:
    """Build and cache the twin's wall unless cached; its file (for a worker process: no array
    crosses back)."""
    f = grid_file(thickness_mm, material, cache_dir)
    if not f.exists():
        save_grid(build_twin_grid(thickness_mm, material=material), f)
    return f


def main(argv: list[str] | None = None) -> int:
    """``python -m rtctl.sim.twin_grid THICKNESS_MM MATERIAL CACHE_DIR``: build and cache one wall
    unless cached, print its file.  rtctl.demo.experiment runs it beside the planner: a plain process
    (a spawn pool's resource tracker outlives its parent, and a run must leave nothing behind)."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m rtctl.sim.twin_grid", description=main.__doc__)
    p.add_argument("thickness_mm", type=float)
    p.add_argument("material")
    p.add_argument("cache_dir", type=Path)
    args = p.parse_args(argv)
    try:
        print(ensure_twin_grid(args.thickness_mm, args.material, args.cache_dir))
    except RtctlError as exc:
        print(exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
