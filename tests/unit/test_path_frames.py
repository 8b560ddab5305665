"""Paths in the part's frame (``frame part``, ``[frames] part``): taken to the base frame once, whole."""

from __future__ import annotations

import numpy as np
import pytest

from rtctl.errors import InputError, PathFileError
from rtctl.examples import thesis_cut_path
from rtctl.geometry import invert, matrix_to_pose, pose_to_matrix
from rtctl.path import ToolPath, format_path, parse_path
from rtctl.path_frames import in_base
from rtctl.pathio import cli as path_cli
from rtctl.runtime.config import Config
from rtctl.runtime.control import Controller

# Where the fixture holds the part: turned 30° about the base's Z and tilted 4° about its X.
T_BASE_PART = (1480.0, -60.0, 790.0, 30.0, 0.0, 4.0)


def as_part_frame(path: ToolPath) -> ToolPath:
    """The base-frame ``path`` as it reads in the part frame, offsets applied, as CAM would write it."""
    T_part_base = invert(pose_to_matrix(T_BASE_PART))
    poses = np.array([matrix_to_pose(T_part_base @ pose_to_matrix(p)) for p in path.commanded_mm_deg])
    return ToolPath(poses, path.feed_mm_min, provenance={"cam": "x"}, frame="part")


def test_a_part_frame_path_loads_as_the_base_frame_path_it_describes() -> None:
    base = thesis_cut_path()
    base = ToolPath(base.points_mm_deg, base.feed_mm_min, np.array([0.0, 0.28, 0.0, 0.0, 0.0, 0.3]))
    back = in_base(as_part_frame(base), T_BASE_PART)
    assert back.frame == "base" and back.feed_mm_min == base.feed_mm_min
    for got, want in zip(back.commanded_mm_deg, base.commanded_mm_deg, strict=True):
        assert np.allclose(pose_to_matrix(got), pose_to_matrix(want), atol=1e-9)
    assert back.length_mm == pytest.approx(base.length_mm, abs=1e-9)
    assert back.provenance["part_frame"]["T_base_part"] == list(T_BASE_PART)  # type: ignore[index]


def test_offsets_are_applied_in_the_part_frame_and_kept_apart_from_the_nominal() -> None:
    nominal = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 180.0], [50.0, 0.0, 0.0, 0.0, 0.0, 180.0]])
    part = ToolPath(nominal, 82.0, np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]), frame="part")
    base = in_base(part, (1500.0, 0.0, 845.0, 90.0, 0.0, 0.0))
    # The part's +Y (its face normal, say) is the base's -X once turned 90° about Z.
    assert np.allclose(base.points_mm_deg[:, :3], [[1500.0, 0.0, 845.0], [1500.0, 50.0, 845.0]])
    assert np.allclose(base.point_offsets_mm_deg[:, :3], [[-0.5, 0.0, 0.0]] * 2)  # type: ignore[index]
    assert np.all(base.static_offset_mm_deg == 0.0)


def test_a_base_frame_path_is_untouched_and_its_file_unchanged() -> None:
    base = thesis_cut_path()
    assert in_base(base, T_BASE_PART) is base
    assert "frame" not in format_path(base).split("\n", 2)[1]


def test_the_frame_line_round_trips_and_a_wrong_one_names_its_line() -> None:
    part = as_part_frame(thesis_cut_path())
    text = format_path(part)
    assert text.splitlines()[1] == "frame part" and parse_path(text).frame == "part"
    bad = text.replace("frame part", "frame tool")
    with pytest.raises(PathFileError, match=r"<text>:2: .*frame must be one of base, part") as err:
        parse_path(bad)
    assert err.value.field == "frame" and err.value.value == "tool"


def test_the_controller_never_takes_a_path_still_in_the_part_frame() -> None:
    ctl = Controller(Config(), None)
    with pytest.raises(PathFileError, match="part frame, not the base frame"):
        ctl.load_path(as_part_frame(thesis_cut_path()))
    assert ctl.path is None


def test_a_part_frame_path_exported_to_krl_needs_the_robots_part_base(tmp_path) -> None:  # type: ignore[no-untyped-def]
    f = tmp_path / "part.path"
    f.write_text(format_path(as_part_frame(thesis_cut_path())))
    out = tmp_path / "cut.src"
    args = path_cli.argparse.Namespace(path=f, krl=out, csv=None, tool_no=1, base_no=0, cdis_mm=0.1)
    with pytest.raises(InputError, match="--base-no"):
        path_cli._export(args)
    assert not out.exists()
    assert path_cli._export(path_cli.argparse.Namespace(**{**vars(args), "base_no": 3})) == 0
    assert "BASE_DATA[3]" in out.read_text()
