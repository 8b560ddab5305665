"""Every module of the package is placed in the architecture the import contracts check
(pyproject.toml, [tool.importlinter]; run by scripts/typecheck.sh in .ci/run).

The contracts name modules (the layout is flat), so a new module that is in neither list would
escape them: this test says where to put it.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# Neither the runtime nor kept apart from it: the command line (it imports each command lazily),
# the frame calibration tools, the example path, the plan cache and the recording summary.
OFFLINE = {
    "rtctl.cli",
    "rtctl.calibration",
    "rtctl.calibration_cli",
    "rtctl.examples",
    "rtctl.plan_cache",
    "rtctl.summary",
}


def package_modules() -> set[str]:
    mods = {"rtctl.drivers", "rtctl.sim"}  # installed from drivers/ and sim/ (package-dir)
    for p in (REPO / "rtctl").iterdir():
        if p.name.startswith("_") or not (p.suffix == ".py" or (p / "__init__.py").exists()):
            continue
        mods.add(f"rtctl.{p.stem}")
    return mods


def test_every_module_is_runtime_apart_or_offline_and_only_one() -> None:
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    runtime_contract = pyproject["tool"]["importlinter"]["contracts"][0]
    runtime = set(runtime_contract["source_modules"])
    apart = {m for m in runtime_contract["forbidden_modules"] if m.startswith("rtctl.")}
    mods = package_modules()
    unplaced = mods - runtime - apart - OFFLINE
    assert not unplaced, (
        f"{sorted(unplaced)}: add to the runtime contract's source_modules (the daemon needs it), "
        "its forbidden_modules (twin, planner, tools), or OFFLINE here"
    )
    assert not (runtime & apart) and not (runtime & OFFLINE) and not (apart & OFFLINE)
    assert (runtime | apart | OFFLINE) - mods == set(), "a contract names a module that does not exist"
