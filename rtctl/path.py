"""Tool-path files: the nominal path, its feed and its offsets.

Format ``rtctl-path/1`` (text, one item per line, ``#`` starts a comment)::

    format rtctl-path/1
    frame part                      # optional: the points are in the part frame ([frames] part)
    feed_mm_min 82                  # programmed feed along the path
    static_offset 0 0.28 0 0 0 0     # x y z mm, a b c deg, added to every point (base frame)
    provenance {"model": "data-driven", "error_fraction": 0.22}   # one JSON object
    columns x_mm y_mm z_mm a_deg b_deg c_deg [dx_mm dy_mm dz_mm da_deg db_deg dc_deg]
    1500.0 -13.7 800.0 0 180 0
    ...

Points are the *nominal* tool pose (tool centre point) in the robot base frame, or with ``frame
part`` in the part's frame, which the daemon takes to the base frame once, when it loads the path
(rtctl/path_frames.py; ``[frames] part`` says where the part is).  The optional
``d*`` columns are per-point offsets (spatially varying compensation) added on top of the static
offset.  The commanded pose of point i is ``point_i + static_offset + point_offset_i``.
Every problem is reported with the file, line and field, and such a path never starts.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from rtctl.errors import PathFileError

FORMAT = "rtctl-path/1"
POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "a_deg", "b_deg", "c_deg")
OFFSET_COLUMNS = ("dx_mm", "dy_mm", "dz_mm", "da_deg", "db_deg", "dc_deg")
FRAMES = ("base", "part")
MAX_ABS_B_DEG = 80.0
MAX_FEED_MM_MIN = 30000.0  # 0.5 m/s: far above any milling feed; a larger number is a typo
# Bounds on any coordinate or offset: a cell is metres across, and KUKA angles lie in ±180°.  A
# number past them is a typo or a unit slip, and near float's range it would overflow to inf in
# the path's own arithmetic (segment lengths) rather than be refused.
MAX_ABS_MM = 100_000.0
MAX_ABS_DEG = 360.0
# The provenance key of a path whose offsets hold the robot's own predicted error (rtctl calibrate
# local apply): it is for an open-loop cut; with the tracker in the loop the error would be taken
# out twice (rtctl/runtime/control.py refuses it then).
ROBOT_LOCAL = "robot_local"


@dataclass
class ToolPath:
    """A validated path. Arrays are float64; poses (N, 6) in mm and degrees."""

    points_mm_deg: NDArray[np.float64]
    feed_mm_min: float
    static_offset_mm_deg: NDArray[np.float64] = field(default_factory=lambda: np.zeros(6))
    point_offsets_mm_deg: NDArray[np.float64] | None = None
    provenance: dict[str, object] = field(default_factory=dict)
    source: str = "<memory>"
    frame: str = "base"  # what the poses and offsets are in: "base" or "part" (FRAMES)

    def __post_init__(self) -> None:
        self.points_mm_deg = np.asarray(self.points_mm_deg, dtype=float)
        self.static_offset_mm_deg = np.asarray(self.static_offset_mm_deg, dtype=float)
        if self.point_offsets_mm_deg is not None:
            self.point_offsets_mm_deg = np.asarray(self.point_offsets_mm_deg, dtype=float)
        validate(self)

    @property
    def commanded_mm_deg(self) -> NDArray[np.float64]:
        """Nominal points with all offsets applied: what the controller tracks."""
        out = self.points_mm_deg + self.static_offset_mm_deg
        if self.point_offsets_mm_deg is not None:
            out = out + self.point_offsets_mm_deg
        return out

    @property
    def robot_offsets(self) -> dict[str, object] | None:
        """What ``rtctl calibrate local apply`` wrote of the robot's planned offsets, or None."""
        v = self.provenance.get(ROBOT_LOCAL)
        return v if isinstance(v, dict) else None

    @property
    def length_mm(self) -> float:
        d = np.diff(self.commanded_mm_deg[:, :3], axis=0)
        return float(np.sum(np.linalg.norm(d, axis=1)))


def validate(path: ToolPath) -> None:
    """Check shapes, finiteness and the feed; raise PathFileError naming the problem."""
    src = path.source
    if path.frame not in FRAMES:
        raise PathFileError(
            f"frame must be one of {', '.join(FRAMES)}", source=src, field="frame", value=path.frame
        )
    p = path.points_mm_deg
    if p.ndim != 2 or p.shape[1] != 6:
        raise PathFileError("points must be an (N, 6) array of x y z a b c", source=src, field="points")
    if p.shape[0] < 2:
        raise PathFileError("a path needs at least 2 points", source=src, field="points", value=p.shape[0])
    if not np.all(np.isfinite(p)):
        i = int(np.argwhere(~np.isfinite(p))[0][0])
        raise PathFileError(f"point {i} is not finite", source=src, field="points")
    for what, arr in (("points", p), ("point_offsets", path.point_offsets_mm_deg)):
        if arr is not None and arr.ndim == 2 and arr.shape[1] == 6 and np.all(np.isfinite(arr)):
            far = (np.abs(arr[:, :3]) > MAX_ABS_MM).any(axis=1) | (np.abs(arr[:, 3:]) > MAX_ABS_DEG).any(
                axis=1
            )
            if far.any():
                i = int(np.argmax(far))
                raise PathFileError(
                    f"{what} {i} beyond ±{MAX_ABS_MM:g} mm or ±{MAX_ABS_DEG:g}°", source=src, field=what
                )
    if not (math.isfinite(path.feed_mm_min) and 0.0 < path.feed_mm_min <= MAX_FEED_MM_MIN):
        raise PathFileError(
            f"feed must be in (0, {MAX_FEED_MM_MIN:g}] mm/min",
            source=src,
            field="feed_mm_min",
            value=path.feed_mm_min,
        )
    if path.static_offset_mm_deg.shape != (6,) or not np.all(np.isfinite(path.static_offset_mm_deg)):
        raise PathFileError("static offset must be 6 finite numbers", source=src, field="static_offset")
    po = path.point_offsets_mm_deg
    if po is not None and (po.shape != p.shape or not np.all(np.isfinite(po))):
        raise PathFileError(
            "point offsets must be finite and one row per point", source=src, field="point_offsets"
        )
    # A, B, C are ZYX Euler angles: at B = ±90° A and C describe the same axis, so orientation
    # errors and corrections there are ill-defined. Refuse paths that come close.
    b = np.abs(path.commanded_mm_deg[:, 4])
    if np.any(b > MAX_ABS_B_DEG):
        i = int(np.argmax(b > MAX_ABS_B_DEG))
        raise PathFileError(
            f"point {i}: |B| > {MAX_ABS_B_DEG:g}° is too close to the Euler singularity "
            "at B = ±90° (express the tool orientation another way, e.g. C = 180°)",
            source=src,
            field="b_deg",
            value=float(path.commanded_mm_deg[i, 4]),
        )
    # The setpoint advances by arc length at the feed, so a zero-length segment (an orientation-only
    # move) has no defined duration: refuse it rather than jump the orientation.
    seg = np.linalg.norm(np.diff(path.commanded_mm_deg[:, :3], axis=0), axis=1)
    if np.any(seg < 1e-6):
        i = int(np.argmax(seg < 1e-6))
        raise PathFileError(f"points {i} and {i + 1} coincide in position", source=src, field="points")


def _numbers(tokens: list[str], source: str, line: int, names: tuple[str, ...]) -> list[float]:
    if len(tokens) != len(names):
        raise PathFileError(
            f"expected {len(names)} numbers ({' '.join(names)})",
            source=source,
            line=line,
            field=names[0] if len(tokens) == 0 else None,
            value=" ".join(tokens),
        )
    out = []
    for tok, name in zip(tokens, names):
        try:
            v = float(tok)
        except ValueError:
            raise PathFileError("not a number", source=source, line=line, field=name, value=tok) from None
        if not math.isfinite(v):
            raise PathFileError("must be finite", source=source, line=line, field=name, value=tok)
        bound = MAX_ABS_DEG if name.endswith("_deg") else MAX_ABS_MM
        if abs(v) > bound:
            unit = "°" if name.endswith("_deg") else " mm"
            raise PathFileError(f"beyond ±{bound:g}{unit}", source=source, line=line, field=name, value=tok)
        out.append(v)
    return out


# The daemon parses a file in a worker thread while its event loop answers the robot every 4 ms
# (rtctl/pathread.py).  A thread holds the GIL through one C call however long it takes: a 4 MB
# file's ``splitlines`` or ``np.array`` of all its rows takes several ms.  In pieces, each C
# call takes about 0.1 ms or less, and the loop gets the GIL back within its switch interval.
_PIECE_CHARS = 16 * 1024
_ROWS_PER_BLOCK = 256


def _lines(text: str) -> Iterator[str]:
    """``text.splitlines()``, a piece of about ``_PIECE_CHARS`` at a time.

    Each piece ends just after a ``\\n``, which is never inside a line break (``\\r\\n`` ends
    with it), so the lines are exactly those of the whole text.

    >>> list(_lines("a\\r\\nb\\rc\\n\\nd")) == "a\\r\\nb\\rc\\n\\nd".splitlines()
    True
    """
    start = 0
    while start < len(text):
        end = text.find("\n", start + _PIECE_CHARS)
        end = len(text) if end < 0 else end + 1
        yield from text[start:end].splitlines()
        start = end


def parse_path(text: str, source: str = "<text>") -> ToolPath:
    """Parse the text of a path file (see module docstring)."""
    feed: float | None = None
    frame = "base"
    static = [0.0] * 6
    provenance: dict[str, object] = {}
    columns: tuple[str, ...] | None = None
    rows: list[list[float]] = []
    blocks: list[NDArray[np.float64]] = []  # the rows so far, _ROWS_PER_BLOCK at a time
    seen_format = False
    for lineno, raw in enumerate(_lines(text), start=1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        if columns is None:
            key, _, rest = body.partition(" ")
            rest = rest.strip()
            # Until its first line shows the text a path file, no error quotes it: the daemon
            # reads files others name, and one line of someone's secret must not come back
            # inside an error message (rtctl/pathread.py).
            if key == "format":
                if rest != FORMAT:
                    raise PathFileError(
                        f"unsupported format, expected 'format {FORMAT}'",
                        source=source,
                        line=lineno,
                        field="format",
                    )
                seen_format = True
            elif not seen_format:
                raise PathFileError(
                    f"not a path file: its first line must be 'format {FORMAT}'", source=source, line=lineno
                )
            elif key == "frame":
                if rest not in FRAMES:
                    raise PathFileError(
                        f"frame must be one of {', '.join(FRAMES)}",
                        source=source,
                        line=lineno,
                        field="frame",
                        value=rest,
                    )
                frame = rest
            elif key == "feed_mm_min":
                feed = _numbers(rest.split(), source, lineno, ("feed_mm_min",))[0]
            elif key == "static_offset":
                static = _numbers(rest.split(), source, lineno, POSE_COLUMNS)
            elif key == "provenance":
                try:
                    obj = json.loads(rest)
                except (ValueError, RecursionError) as exc:  # JSONDecodeError, an integer past
                    # int()'s 4300 digits, or arrays nested deeper than the interpreter's stack
                    why = exc.msg if isinstance(exc, json.JSONDecodeError) else str(exc)
                    raise PathFileError(
                        f"provenance is not JSON: {why}", source=source, line=lineno, field="provenance"
                    ) from None
                if not isinstance(obj, dict):
                    raise PathFileError(
                        "provenance must be a JSON object", source=source, line=lineno, field="provenance"
                    )
                provenance = obj
            elif key == "columns":
                cols = tuple(rest.split())
                if cols not in (POSE_COLUMNS, POSE_COLUMNS + OFFSET_COLUMNS):
                    raise PathFileError(
                        f"columns must be '{' '.join(POSE_COLUMNS)}' optionally followed by "
                        f"'{' '.join(OFFSET_COLUMNS)}'",
                        source=source,
                        line=lineno,
                        field="columns",
                        value=rest,
                    )
                columns = cols
            else:
                raise PathFileError("unknown keyword", source=source, line=lineno, field=key)
            continue
        rows.append(_numbers(body.split(), source, lineno, columns))
        if len(rows) == _ROWS_PER_BLOCK:
            blocks.append(np.array(rows))
            rows = []
    if not seen_format:
        raise PathFileError(f"empty file: expected 'format {FORMAT}'", source=source)
    if feed is None:
        raise PathFileError("missing feed_mm_min", source=source, field="feed_mm_min")
    if rows:
        blocks.append(np.array(rows))
    if columns is None or not blocks:
        raise PathFileError(
            "no points (a 'columns' line followed by point rows)", source=source, field="columns"
        )
    arr = np.concatenate(blocks)
    offsets = arr[:, 6:12] if arr.shape[1] == 12 else None
    return ToolPath(arr[:, :6], feed, np.array(static), offsets, provenance, source, frame)


def load_path(file: Path | str) -> ToolPath:
    """Read and validate a path file."""
    file = Path(file)
    try:
        text = file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PathFileError(f"cannot read: {exc}", source=str(file)) from exc
    return parse_path(text, source=str(file))


def format_path(path: ToolPath) -> str:
    """The file text of a path (round-trips through :func:`parse_path`)."""
    lines = [
        f"format {FORMAT}",
        *(["frame part"] if path.frame == "part" else []),  # base: the files before frames existed
        f"feed_mm_min {path.feed_mm_min:.6g}",
        "static_offset " + " ".join(f"{v:.6f}" for v in path.static_offset_mm_deg),
    ]
    if path.provenance:
        lines.append("provenance " + json.dumps(path.provenance, sort_keys=True))
    po = path.point_offsets_mm_deg
    lines.append("columns " + " ".join(POSE_COLUMNS + (OFFSET_COLUMNS if po is not None else ())))
    for i, row in enumerate(path.points_mm_deg):
        vals = list(row) + (list(po[i]) if po is not None else [])
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    return "\n".join(lines) + "\n"


def save_path(path: ToolPath, file: Path | str) -> None:
    """Write a path file atomically (write a sibling, then rename)."""
    file = Path(file)
    tmp = file.with_name(file.name + ".tmp")
    tmp.write_text(format_path(path), encoding="utf-8")
    tmp.replace(file)
