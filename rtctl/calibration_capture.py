"""``rtctl calibrate capture --out FILE``: one frame-calibration pair from the running daemon.

Run once per pose of the capture program (krl/rtctl_capture.src, docs/commissioning.md section
6): the daemon takes the robot's reported pose and joints and the tracker's raw sample at one
moment (rtctl/runtime/capture.py), then tells the robot program to move on (``--stay``: not).
The row is appended to FILE, in the columns ``rtctl calibrate --pairs`` reads; the file is
rewritten whole through a temporary file, so an interrupted capture never leaves half a row.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from rtctl.calibration import JOINT_COLUMNS, POINT_COLUMNS, POSE_COLUMNS
from rtctl.errors import CalibrationError

HEADER = ("id", *POINT_COLUMNS, *POSE_COLUMNS, *JOINT_COLUMNS)
TITLE = "# rtctl calibrate capture: robot RIst and joints (base frame), tracker raw sample (tracker frame)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, metavar="FILE", help="pairs CSV to append to (capture)")
    parser.add_argument("--id", help="the row's id (default: pose<n>)")
    parser.add_argument(
        "--stay", action="store_true", help="capture only; the robot program does not move on"
    )
    parser.add_argument("--socket", type=Path, help="the daemon's control socket (as for rtctl status)")


def row_values(pair: dict[str, Any]) -> list[float]:
    """The pair's numbers in HEADER's order after ``id``."""
    robot, abc, tr = pair["robot_mm"], pair["robot_abc_deg"], pair["tracker_mm"]
    q, joints = pair["tracker_quat_wxyz"], pair["robot_joints_deg"]
    return [*robot, *tr, *abc, *q, *joints]


def existing_rows(out: Path) -> list[str]:
    """The data lines already in ``out`` (none if it does not exist), its header checked."""
    try:
        lines = out.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        return []
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"cannot read the pairs file: {exc}", source=str(out)) from exc
    body = [(n, s) for n, s in enumerate(lines, start=1) if s.strip() and not s.startswith("#")]
    if not body:
        return []
    n, head = body[0]
    if tuple(c.strip() for c in head.split(",")) != HEADER:
        raise CalibrationError(
            "not a file rtctl calibrate capture wrote (its header differs); give a new --out",
            source=str(out),
            line=n,
        )
    return [s for _n, s in body[1:]]


def append_row(out: Path, row_id: str, values: list[float]) -> int:
    """Append one row (the whole file rewritten through a temporary file); the rows now in it."""
    rows = existing_rows(out)
    if "," in row_id:
        raise CalibrationError("an id may not contain a comma", field="id", value=row_id)
    rows.append(",".join([row_id, *(f"{v:.6f}" for v in values)]))
    text = "\n".join([TITLE, ",".join(HEADER), *rows]) + "\n"
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return len(rows)


def run(args: argparse.Namespace) -> int:
    from rtctl.api import DaemonUnreachable, call_first, client_socket_paths

    if args.out is None:
        raise CalibrationError("capture needs --out FILE (the pairs CSV to append to)")
    rows_before = len(existing_rows(args.out))  # a foreign file is refused before the robot moves on
    paths = (args.socket,) if args.socket else client_socket_paths()
    try:
        _path, reply = asyncio.run(call_first(paths, "pair", stay=bool(args.stay)))
    except DaemonUnreachable as exc:
        print(f"rtctl: {exc}", file=sys.stderr)
        return 1
    except (OSError, TimeoutError) as exc:
        print(f"rtctl: the daemon did not answer: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    if not reply.get("ok"):
        print(f"rtctl: {reply.get('error')}", file=sys.stderr)
        return 1
    pair = reply["pair"]
    n = append_row(args.out, args.id or f"pose{rows_before + 1}", row_values(pair))
    x, y, z = pair["robot_mm"]
    print(
        f"{args.out}: row {n}: robot at {x:.2f}, {y:.2f}, {z:.2f} mm; tracker sample "
        f"{pair['tracker_seq']} ({pair['tracker_age_ms']:.1f} ms old)"
        + ("" if args.stay else "; the robot program moves on")
    )
    return 0
