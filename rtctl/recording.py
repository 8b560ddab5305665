"""The cycle recording's format, in one place: what the recorder writes and every reader reads.

A recording is ASCII CSV, one row per robot packet, whole lines only::

    # rtctl recording v1
    ipoc,t_rx_ns,t_tx_ns,state,phase,robot_delay,sp_x,...,est_rejected
    123456,81234567890123,81234567951234,running,cut,0,1480.00000,...

Columns (frames and units in the names' convention of docs/control.md):

- ``ipoc``: the robot's packet stamp (ms); ``t_rx_ns``/``t_tx_ns``: CLOCK_MONOTONIC at receive
  and at ``sendto`` of the reply (0: no reply went out);
- ``state``, ``phase``: the daemon's safety state and the motion phase (text);
- ``robot_delay``: the robot's Delay field (the late replies it has counted);
- ``sp_*``: setpoint, ``m_*``: measured tool pose (empty without a measurement), ``e_*``: error;
  x, y, z in mm and a, b, c in degrees, robot base frame (KUKA ZYX);
- ``corr_*``: the correction sent (RKorr: this cycle's step in relative mode, the total in
  absolute mode; AKorr A1..A6 in degrees in joint mode);
- ``tracker_status``, ``tracker_age_us``, ``tracker_seq``: the tracker sample the cycle used (-1:
  none); ``est_rejected``: the estimator's rejected-sample count (-1: no estimator);
- ``reply``: how the reply was made (text): ``prepared`` before the packet arrived, or computed on
  its arrival and why (rtctl/runtime/prepared.py: ``first``, ``early``, ``ipoc``, ``delay``, ``changed``,
  ``stale``, ``joint``, ``retract``; ``off``: preparation switched off).  Recordings made before this
  column existed read without it (the columns are read by name).

Floats have 5 decimals; NaN (no measurement) is an empty field.  The recorder flushes whole lines,
so only the last line can be torn by a kill: readers drop it.  A file in another format or version
is refused by name, so an old recording never reads as wrong numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple, TextIO

import numpy as np

from rtctl.errors import InputError

FORMAT_LINE = "# rtctl recording v1"


class CycleRow(NamedTuple):
    """One cycle's row: the recording's columns, in this order (the header is these names)."""

    ipoc: int
    t_rx_ns: int
    t_tx_ns: int  # 0 until the link stamps the send (Recorder.stamp_tx)
    state: str
    phase: str
    robot_delay: int
    sp_x: float
    sp_y: float
    sp_z: float
    sp_a: float
    sp_b: float
    sp_c: float
    m_x: float
    m_y: float
    m_z: float
    m_a: float
    m_b: float
    m_c: float
    e_x: float
    e_y: float
    e_z: float
    e_a: float
    e_b: float
    e_c: float
    corr_x: float
    corr_y: float
    corr_z: float
    corr_a: float
    corr_b: float
    corr_c: float
    tracker_status: int
    tracker_age_us: int
    tracker_seq: int
    est_rejected: int
    reply: str
    # What steers the cut: "closed" (the tracker, feedback on), "open" (feedback off: the robot's
    # own accuracy), "open-planned" (feedback off, the path carrying the robot's predicted error
    # as offsets: rtctl calibrate local apply).
    loop: str


RECORD_FIELDS: tuple[str, ...] = CycleRow._fields
TEXT_FIELDS = ("state", "phase", "reply", "loop")
# What every reader needs; the rest are read by name where they exist ("reply", "loop" came later).
REQUIRED_FIELDS = ("ipoc", "t_rx_ns", "t_tx_ns", "state", "phase")
HEADER = FORMAT_LINE + "\n" + ",".join(RECORD_FIELDS) + "\n"


def format_value(v: object) -> str:
    """One field as the recorder writes it.

    >>> [format_value(v) for v in (1.5, float("nan"), 7, "cut")]
    ['1.50000', '', '7', 'cut']
    """
    if isinstance(v, float):
        return "" if v != v else f"{v:.5f}"
    return str(v)


def parse_header(lines: Sequence[str], source: str) -> tuple[str, ...]:
    """The column names, from a recording's first two lines (without their newlines).

    >>> parse_header([FORMAT_LINE, ",".join(RECORD_FIELDS)], "f.csv") == RECORD_FIELDS
    True
    >>> parse_header(["# rtctl recording v0", "ipoc"], "old.csv")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    rtctl.errors.InputError: old.csv:1: recording format '# rtctl recording v0', this rtctl reads ...
    """
    if not lines or not lines[0].startswith("# rtctl recording"):
        raise InputError("not an rtctl recording (missing header)", source=source, line=1)
    if lines[0] != FORMAT_LINE:
        raise InputError(
            f"recording format {lines[0]!r}, this rtctl reads {FORMAT_LINE!r}", source=source, line=1
        )
    if len(lines) < 2:
        raise InputError("no cycles recorded (the file ends inside its header)", source=source, line=2)
    names = tuple(lines[1].split(","))
    missing = [n for n in REQUIRED_FIELDS if n not in names]
    if missing:
        raise InputError(f"column(s) {', '.join(missing)} missing", source=source, line=2)
    return names


def read_header(f: TextIO, source: str) -> tuple[str, ...]:
    """Read and check the two header lines of an open recording; the column names."""
    first = [f.readline().rstrip("\n"), f.readline()]
    if not first[1].endswith("\n"):
        first.pop()  # the file ends inside its header
    return parse_header([line.rstrip("\n") for line in first], source)


def cut_stretches(cols: dict[str, np.ndarray]) -> list[tuple[int, int]]:
    """(start, end) rows of each stretch of a loaded recording that ran a path's cut phase.
    Running only: once the path is done (or held) the phase still reads "cut" but no setpoint is
    tracked."""
    cut = (cols["phase"] == "cut") & (cols["state"] == "running")
    edges = np.flatnonzero(np.diff(np.concatenate([[0], cut.astype(int), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def load_recording(file: Path | str) -> dict[str, np.ndarray]:
    """Columns of a recording as arrays (numbers as float, state/phase as str).

    The recorder writes whole lines, each ending in a newline, so only the last line can be torn
    (a kill mid-write): it is dropped.  Every line before it must parse; one that does not is an
    :class:`InputError` naming the file, the line and the field.  A file that ends inside its
    two-line header (killed right after start) holds no cycles and says so.
    """
    file = Path(file)
    src = str(file)
    try:
        text = file.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read recording: {exc}", source=src) from exc
    lines = text.split("\n")
    lines.pop()  # "" after the final newline, or the torn last line
    header = list(parse_header(lines[:2], src))
    text_cols = [i for i, name in enumerate(header) if name in TEXT_FIELDS]
    num_cols = [i for i, name in enumerate(header) if name not in TEXT_FIELDS]
    nums: list[list[float]] = []
    texts: list[list[str]] = []
    for lineno, line in enumerate(lines[2:], start=3):
        row = line.split(",")  # the recorder never quotes: no field contains a comma
        if len(row) != len(header):
            raise InputError(f"expected {len(header)} fields, found {len(row)}", source=src, line=lineno)
        vals = []
        for i in num_cols:
            v = row[i]
            try:
                vals.append(float(v) if v else math.nan)  # NaN is written as an empty field
            except ValueError:
                raise InputError("not a number", source=src, line=lineno, field=header[i], value=v) from None
        nums.append(vals)
        texts.append([row[i] for i in text_cols])
    num = np.array(nums, dtype=float).reshape(len(nums), len(num_cols))
    by_index = {i: num[:, k].copy() for k, i in enumerate(num_cols)}
    by_index |= {i: np.array([t[k] for t in texts], dtype=object) for k, i in enumerate(text_cols)}
    return {name: by_index[i] for i, name in enumerate(header)}
