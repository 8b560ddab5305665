"""Path files: round trip and validation errors that name file, line and field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rtctl.errors import PathFileError
from rtctl.examples import thesis_cut_path
from rtctl.path import format_path, load_path, parse_path, save_path

REPO = Path(__file__).resolve().parents[3]
GOOD = """format rtctl-path/1
feed_mm_min 82
static_offset 0 0.3 0 0 0 0
provenance {"model": "data-driven"}
columns x_mm y_mm z_mm a_deg b_deg c_deg
1480 -11.7 810 0 0 180
1570 -11.7 810 0 0 180
"""


def test_round_trip_keeps_points_offsets_and_provenance(tmp_path: Path) -> None:
    p = parse_path(GOOD)
    p.point_offsets_mm_deg = np.tile([0.0, 0.01, 0, 0, 0, 0.1], (2, 1))
    f = tmp_path / "p.path"
    save_path(p, f)
    q = load_path(f)
    assert np.allclose(q.points_mm_deg, p.points_mm_deg)
    assert np.allclose(q.commanded_mm_deg[:, 1], -11.7 + 0.3 + 0.01)
    assert q.provenance == {"model": "data-driven"}
    assert q.feed_mm_min == 82.0


def test_shipped_example_is_the_thesis_cut() -> None:
    ex = load_path(REPO / "examples" / "thesis-cut.path")
    ref = thesis_cut_path()
    assert np.allclose(ex.points_mm_deg, ref.points_mm_deg)
    assert ex.feed_mm_min == 82.0
    assert ex.length_mm == pytest.approx(90.0)  # 50 mm plate + 20 mm clearance each side


@pytest.mark.parametrize(
    ("text", "line", "field"),
    [
        (GOOD.replace("feed_mm_min 82", "feed_mm_min fast"), 2, "feed_mm_min"),
        (GOOD.replace("feed_mm_min 82", "feed_mm_min -5"), None, "feed_mm_min"),
        (GOOD.replace("1570 -11.7 810", "1570 -11.7 abc"), 7, "z_mm"),
        (GOOD.replace("1570 -11.7 810", "1570 nan 810"), 7, "y_mm"),
        (GOOD.replace("1570 -11.7 810 0 0 180", "1570 -11.7 810 0 0"), 7, None),
        (GOOD.replace("columns x_mm", "columns q_mm"), 5, "columns"),
        (GOOD.replace("static_offset 0 0.3 0 0 0 0", "static_offset 0 0.3"), 3, None),
        (GOOD.replace('{"model": "data-driven"}', "{oops"), 4, "provenance"),
        (GOOD.replace("provenance", "speed 3\nprovenance"), 4, "speed"),
        (GOOD.replace("rtctl-path/1", "rtctl-path/9"), 1, "format"),
        (GOOD.replace("1570 -11.7 810 0 0 180", "1480 -11.7 810 0 0 180"), None, "points"),
        (GOOD.replace(" 0 0 180", " 0 89 180"), None, "b_deg"),
        (GOOD.replace("1570 -11.7 810", "1570 -11.7 1e300"), 7, "z_mm"),  # would overflow to inf
        (GOOD.replace("1570 -11.7 810 0 0 180", "1570 -11.7 810 0 0 1800"), 7, "c_deg"),
    ],
)
def test_bad_files_name_the_line_and_field(text: str, line: int | None, field: str | None) -> None:
    with pytest.raises(PathFileError) as ei:
        parse_path(text, source="cut.path")
    err = ei.value
    assert err.source == "cut.path"
    assert err.line == line
    assert err.field == field
    assert str(err).startswith("cut.path")


def test_empty_and_pointless_files_are_refused() -> None:
    with pytest.raises(PathFileError, match="empty"):
        parse_path("# nothing\n")
    with pytest.raises(PathFileError, match="no points"):
        parse_path("format rtctl-path/1\nfeed_mm_min 82\n")
    with pytest.raises(PathFileError, match="at least 2"):
        parse_path(GOOD.rsplit("\n", 2)[0] + "\n")


def test_unreadable_file_is_a_path_error(tmp_path: Path) -> None:
    with pytest.raises(PathFileError, match="cannot read"):
        load_path(tmp_path / "missing.path")
    (tmp_path / "bin.path").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(PathFileError, match="cannot read"):
        load_path(tmp_path / "bin.path")


def test_format_is_stable_text() -> None:
    text = format_path(parse_path(GOOD))
    assert text.splitlines()[0] == "format rtctl-path/1"
    assert parse_path(text).feed_mm_min == 82.0
