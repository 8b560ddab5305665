"""``rtctl path import`` and ``rtctl path export``.

::

    rtctl path import CUT.src --out cut.path [--feed-mm-min 82] [--chord-tol-mm 0.001]
    rtctl path import part.nc --out cut.path [--tool-abc-deg 0 0 180]
    rtctl path export cut.path --krl CUT.src [--tool-no 1] [--base-no 0] [--cdis-mm 0.1] [--csv cut.csv]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rtctl.examples import TOOL_DOWN_ABC_DEG


def add_subcommands(subparsers: Any) -> None:
    p = subparsers.add_parser("path", help="import CSV / KRL / G-code paths, export KRL or CSV")
    psub = p.add_subparsers(dest="path_action", required=True)

    i = psub.add_parser("import", help="read a CSV, KRL .src or G-code file as an rtctl-path/1 file")
    i.add_argument("file", type=Path, help=".csv, .src (its .dat beside it), or .nc/.ngc/.gcode/.tap")
    i.add_argument("--out", type=Path, required=True, help="the rtctl-path/1 file to write")
    i.add_argument("--format", choices=("csv", "krl", "gcode"), help="default: from the suffix")
    i.add_argument("--feed-mm-min", type=float, help="run the whole path at this feed (overrides the file's)")
    i.add_argument(
        "--tool-abc-deg",
        type=float,
        nargs=3,
        default=TOOL_DOWN_ABC_DEG,
        metavar=("A", "B", "C"),
        help="tool orientation for G-code and a CSV without a b c (default: tool down, 0 0 180)",
    )
    i.add_argument(
        "--chord-tol-mm", type=float, default=0.001, help="arcs become points within this (default 0.001)"
    )
    i.add_argument(
        "--frame",
        choices=("base", "part"),
        default="base",
        help="what the file's coordinates are in: the robot's base (default), or the part's frame,"
        " which the daemon takes through [frames] part when it loads the path (CAM output usually)",
    )
    i.set_defaults(fn=_import)

    e = psub.add_parser("export", help="write an rtctl path as a KRL program (compensation baked in)")
    e.add_argument("path", type=Path, help="the rtctl-path/1 file")
    e.add_argument("--krl", type=Path, help="OUT.src (OUT.dat is written beside it)")
    e.add_argument("--csv", type=Path, help="also/instead: the commanded poses as CSV")
    e.add_argument("--tool-no", type=int, default=1, help="TOOL_DATA[n] of the path's TCP (default 1)")
    e.add_argument("--base-no", type=int, default=0, help="BASE_DATA[n] of the path's frame (0: $NULLFRAME)")
    e.add_argument(
        "--cdis-mm", type=float, default=0.1, help="blending at each point, C_DIS (0: exact stops)"
    )
    e.set_defaults(fn=_export)


def _import(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from rtctl.errors import InputError
    from rtctl.path import MAX_ABS_B_DEG, MAX_FEED_MM_MIN, format_path
    from rtctl.pathio import import_path
    from rtctl.pathio.common import ImportOptions, write_atomically

    if not args.chord_tol_mm > 0:
        raise InputError("must be > 0", source="<cli>", field="--chord-tol-mm", value=args.chord_tol_mm)
    if args.feed_mm_min is not None and not 0 < args.feed_mm_min <= MAX_FEED_MM_MIN:
        raise InputError(
            f"must be in (0, {MAX_FEED_MM_MIN:g}]",
            source="<cli>",
            field="--feed-mm-min",
            value=args.feed_mm_min,
        )
    if not abs(args.tool_abc_deg[1]) <= MAX_ABS_B_DEG:
        raise InputError(
            f"|B| must be <= {MAX_ABS_B_DEG:g}° (Euler singularity at ±90°)",
            source="<cli>",
            field="--tool-abc-deg",
            value=args.tool_abc_deg[1],
        )
    opts = ImportOptions(args.feed_mm_min, tuple(args.tool_abc_deg), args.chord_tol_mm)
    path = replace(import_path(args.file, opts, args.format), frame=args.frame)
    write_atomically({args.out: format_path(path)})
    print(
        f"wrote {args.out}: {len(path.points_mm_deg)} points, {path.length_mm:.3f} mm "
        f"at {path.feed_mm_min:g} mm/min"
    )
    notes = path.provenance.get("notes")
    for note in notes if isinstance(notes, list) else []:
        print(f"  note: {note}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from rtctl.errors import InputError
    from rtctl.path import load_path
    from rtctl.pathio.common import write_atomically
    from rtctl.pathio.csvpath import format_csv
    from rtctl.pathio.krlwrite import format_krl

    if args.krl is None and args.csv is None:
        raise InputError("give --krl OUT.src and/or --csv OUT.csv", source="<cli>", field="--krl")
    if args.tool_no < 1 or args.base_no < 0 or not args.cdis_mm >= 0:
        raise InputError("--tool-no >= 1, --base-no >= 0, --cdis-mm >= 0", source="<cli>")
    path = load_path(args.path)
    if path.frame == "part" and args.base_no == 0:
        # The robot moves in $BASE: a part-frame path's poses mean nothing in $NULLFRAME.
        raise InputError(
            "the path is in the part frame: give --base-no n, the robot's BASE_DATA[n] that holds"
            " the part frame",
            source=str(args.path),
            field="--base-no",
        )
    files: dict[Path, str] = {}
    if args.krl is not None:
        if args.krl.suffix.lower() != ".src":
            raise InputError("must end in .src", source="<cli>", field="--krl", value=str(args.krl))
        src, dat = format_krl(
            path, args.krl.stem, tool_no=args.tool_no, base_no=args.base_no, cdis_mm=args.cdis_mm
        )
        files[args.krl.with_suffix(".dat")] = dat
        files[args.krl] = src
    if args.csv is not None:
        files[args.csv] = format_csv(path)
    write_atomically(files)
    for f in files:
        print(f"wrote {f}")
    return 0
