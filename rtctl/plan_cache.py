"""Where the demo keeps what it computed once: the planner's plans (rtctl.demo.experiment) and the
twin's wall grids (rtctl.sim.twin_grid), keyed by their inputs and the source that made them."""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # only a type here: the twin (rtctl.sim.twin_grid) uses this module too, and
    # must not load the planner's models (the import contracts in pyproject.toml)
    from rtctl.compensation.planner import PlanInputs


def default_cache_dir() -> Path:
    """$RTCTL_CACHE, else $XDG_CACHE_HOME/rtctl, else ~/.cache/rtctl."""
    if os.environ.get("RTCTL_CACHE"):
        return Path(os.environ["RTCTL_CACHE"])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "rtctl"


def _planner_source_hash() -> str:
    """Hash of the planner's source: a cached plan goes stale when the planner changes."""
    import rtctl.compensation as comp

    h = hashlib.sha256()
    for f in sorted(Path(comp.__file__).parent.glob("*.py")):
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def plan_file(inputs: PlanInputs, cache_dir: Path | None = None) -> Path:
    desc = {
        "planner": _planner_source_hash(),
        "geometry": asdict(inputs.geometry()),
        "mesh": asdict(inputs.mesh),
        "material": inputs.material,
        "tool": asdict(inputs.tool),
        "cut": asdict(inputs.cut),
        "x": inputs.x_mm,
        "z": inputs.z_mm,
        "v": 2,
    }
    key = hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()[:16]
    return (cache_dir or default_cache_dir()) / f"plan-{inputs.thickness_mm:g}mm-{key}.json"
