"""A path written in the part's frame, taken to the robot's base frame once, when it is loaded.

CAM output, a measured part and a plan made for the part are naturally in the part's frame; the
controller, the recording and the robot work in the base frame.  ``[frames] part`` says where
the part is (its frame in the base, x y z mm, a b c deg: measured with the tracker, or the
robot's BASE_DATA of the fixture).  Each pose goes through it whole, so orientations turn with
the part; the offsets (static and per point) are applied in the part frame first, where the
plan computed them, and what they come to in the base frame is kept as per-point offsets, so
the loaded path still shows the nominal path and its compensation apart.

>>> from rtctl.path import ToolPath
>>> p = ToolPath([[0, 0, 0, 0, 0, 180], [10, 0, 0, 0, 0, 180]], 60.0, [0, 0.5, 0, 0, 0, 0], frame="part")
>>> b = in_base(p, (1500.0, -30.0, 800.0, 90.0, 0.0, 0.0))  # the part turned 90° about Z
>>> b.frame, b.points_mm_deg[1, :3].round(6).tolist(), b.commanded_mm_deg[0, :3].round(6).tolist()
('base', [1500.0, -20.0, 800.0], [1499.5, -30.0, 800.0])
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rtctl.errors import PathFileError
from rtctl.geometry import matrix_to_pose, pose_to_matrix
from rtctl.path import ToolPath


def _poses_in_base(T_base_part: NDArray[np.float64], poses: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([matrix_to_pose(T_base_part @ pose_to_matrix(p)) for p in poses])


def require_base(path: ToolPath) -> None:
    """PathFileError unless ``path`` is in the base frame (the controller's only one)."""
    if path.frame != "base":
        raise PathFileError(f"the path is in the {path.frame} frame, not the base frame", source=path.source)


def in_base(path: ToolPath, T_base_part: tuple[float, ...]) -> ToolPath:
    """``path`` in the base frame: unchanged if it is in it already."""
    if path.frame == "base":
        return path
    T = pose_to_matrix(T_base_part)
    nominal = _poses_in_base(T, path.points_mm_deg)
    commanded = _poses_in_base(T, path.commanded_mm_deg)
    offsets = commanded - nominal
    offsets[:, 3:] = (offsets[:, 3:] + 180.0) % 360.0 - 180.0  # an angle's offset, never ~360°
    has_offsets = bool(np.any(path.static_offset_mm_deg != 0) or path.point_offsets_mm_deg is not None)
    provenance = {
        **path.provenance,
        "part_frame": {
            "T_base_part": [float(v) for v in T_base_part],
            "static_offset_in_part": [float(v) for v in path.static_offset_mm_deg],
        },
    }
    return ToolPath(
        nominal,
        path.feed_mm_min,
        np.zeros(6),
        offsets if has_offsets else None,
        provenance,
        path.source,
        "base",
    )
