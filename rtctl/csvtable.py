"""A CSV of named number columns: the format of the calibration inputs (pairs, loads).

A header line names the columns, in any order; ``#`` lines and blanks are skipped; every error is
a :class:`~rtctl.errors.CalibrationError` naming the file, the line and the field.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rtctl.errors import CalibrationError


@dataclass(frozen=True)
class Table:
    source: str
    header: list[str]
    header_line: int
    lines: list[int]  # the file line of each data row
    rows: list[str]  # each data row's text, stripped

    def require(self, columns: Sequence[str]) -> None:
        for name in columns:
            if name not in self.header:
                raise CalibrationError(
                    "required column missing", source=self.source, line=self.header_line, field=name
                )

    def numbers(self, columns: Sequence[str]) -> NDArray[np.float64]:
        """(N, len(columns)) the rows' values of ``columns``, each a finite number."""
        idx = [self.header.index(c) for c in columns]
        rows = []
        for lineno, row in zip(self.lines, self.rows, strict=True):
            cells = [c.strip() for c in row.split(",")]
            if len(cells) != len(self.header):
                raise CalibrationError(
                    f"expected {len(self.header)} fields, got {len(cells)}",
                    source=self.source,
                    line=lineno,
                    value=row,
                )
            vals = []
            for name, k in zip(columns, idx, strict=True):
                try:
                    v = float(cells[k])
                except ValueError:
                    raise CalibrationError(
                        "not a number", source=self.source, line=lineno, field=name, value=cells[k]
                    ) from None
                if not math.isfinite(v):
                    raise CalibrationError(
                        "not a finite number", source=self.source, line=lineno, field=name, value=cells[k]
                    )
                vals.append(v)
            rows.append(vals)
        return np.array(rows, dtype=float).reshape(len(rows), len(columns))


def read_table(path: str, what: str, known: Collection[str]) -> Table:
    """The header and rows of ``path`` (``what`` names it in errors); columns must be ``known``."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise CalibrationError(f"cannot read {what}: {exc.strerror}", source=path) from exc
    except UnicodeDecodeError as exc:  # e.g. a spreadsheet's UTF-16 export
        raise CalibrationError(f"{what} is not UTF-8 text: {exc}", source=path) from exc
    header: list[str] | None = None
    header_line = 0
    lines: list[int] = []
    rows: list[str] = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        if header is not None:
            rows.append(s)
            lines.append(lineno)
            continue
        cells = [c.strip() for c in s.split(",")]
        for name in cells:
            if name not in known:
                raise CalibrationError("unknown column", source=path, line=lineno, field=name)
            if cells.count(name) > 1:
                raise CalibrationError("column appears twice", source=path, line=lineno, field=name)
        header, header_line = cells, lineno
    if header is None:
        raise CalibrationError("file is empty (no header line)", source=path)
    return Table(path, header, header_line, lines, rows)
