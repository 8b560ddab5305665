"""Checks every tracker backend applies to a sample before publishing it.

A sample is accepted only if all seven numbers are finite, the quaternion is a unit quaternion
(within 1e-3) and no reserved status bit is set. These are the protocol's rules
(docs/tracker-protocol.md) and the ADS layout's (docs/ads-tracker.md), kept in one place so both
backends reject the same things.

>>> sample_or_reason(1, 0.0, 1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0, 0, 5.0).position_mm
(1.0, 2.0, 3.0)
>>> sample_or_reason(1, 0.0, float("nan"), 2.0, 3.0, 1.0, 0.0, 0.0, 0.0, 0, 5.0)
'non-finite value'
"""

from __future__ import annotations

from rtctl.drivers.tracker import TrackerSample, TrackerStatus

STATUS_MASK = int(
    TrackerStatus.BEAM_BROKEN
    | TrackerStatus.NOT_READY
    | TrackerStatus.SPEED_WARNING
    | TrackerStatus.INVALID_6D
)
_QUAT_NORM_TOL = 1e-3  # |‖q‖² − 1| limit; wire rounding is ~1e-9, a corrupt value is far off


def sample_or_reason(
    seq: int,
    t_tracker_s: float,
    x_mm: float,
    y_mm: float,
    z_mm: float,
    qw: float,
    qx: float,
    qy: float,
    qz: float,
    status: int,
    t_rx_mono_s: float,
) -> TrackerSample | str:
    """A validated sample, or a short reason why the values are not one."""
    total = x_mm + y_mm + z_mm + qw + qx + qy + qz
    # One test for all seven: a NaN or ±inf anywhere makes the sum NaN/inf, and x - x != 0 then.
    if total - total != 0.0:
        return "non-finite value"
    if abs(qw * qw + qx * qx + qy * qy + qz * qz - 1.0) > _QUAT_NORM_TOL:
        return "quaternion is not unit length"
    if status & ~STATUS_MASK or status < 0:
        return f"reserved status bits set ({status:#x})"
    if seq < 0:
        return "negative seq"
    return TrackerSample(
        seq, t_tracker_s, t_rx_mono_s, (x_mm, y_mm, z_mm), (qw, qx, qy, qz), TrackerStatus(status)
    )
