"""Poses and rigid transforms in KUKA's convention.

A pose is ``(x, y, z, a, b, c)``: position in mm, then the rotations A about Z, B about Y and C
about X in degrees, composed as R = Rz(A)·Ry(B)·Rx(C) (KUKA's ZYX Euler order).  Transforms are
4×4 homogeneous matrices named ``T_to_from``: ``T_base_tracker`` maps tracker-frame coordinates
into the robot base frame (``p_base = T_base_tracker @ p_tracker``).

>>> import numpy as np
>>> T = pose_to_matrix(np.array([10.0, 0.0, 0.0, 90.0, 0.0, 0.0]))
>>> np.round(T @ np.array([1.0, 0.0, 0.0, 1.0]), 6).tolist()
[10.0, 1.0, 0.0, 1.0]
>>> np.round(matrix_to_pose(T), 6).tolist()
[10.0, 0.0, 0.0, 90.0, 0.0, 0.0]
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Vec = NDArray[np.float64]

IDENTITY_POSE: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def rot_zyx_deg(a_deg: float, b_deg: float, c_deg: float) -> Vec:
    """Rotation matrix R = Rz(A)·Ry(B)·Rx(C), angles in degrees."""
    a, b, c = math.radians(a_deg), math.radians(b_deg), math.radians(c_deg)
    ca, sa, cb, sb, cc, sc = math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c), math.sin(c)
    return np.array(
        [
            [ca * cb, ca * sb * sc - sa * cc, ca * sb * cc + sa * sc],
            [sa * cb, sa * sb * sc + ca * cc, sa * sb * cc - ca * sc],
            [-sb, cb * sc, cb * cc],
        ]
    )


def rot_to_zyx_deg(R: Vec) -> tuple[float, float, float]:
    """Inverse of :func:`rot_zyx_deg`; at B = ±90° (gimbal lock) C is set to 0."""
    sb = -float(R[2, 0])
    sb = max(-1.0, min(1.0, sb))
    b = math.asin(sb)
    if abs(abs(sb) - 1.0) < 1e-9:
        # Gimbal lock: only A ∓ C is defined; keep C = 0 so the result is deterministic.
        a = math.atan2(-float(R[0, 1]), float(R[1, 1]))
        c = 0.0
    else:
        a = math.atan2(float(R[1, 0]), float(R[0, 0]))
        c = math.atan2(float(R[2, 1]), float(R[2, 2]))
    return math.degrees(a), math.degrees(b), math.degrees(c)


def quat_to_zyx_deg(q: tuple[float, ...]) -> tuple[float, float, float]:
    """KUKA A, B, C (deg) of a unit quaternion (w, x, y, z): ``rot_to_zyx_deg(quat_wxyz_to_rot(q))``
    from the five matrix entries it reads, in floats.

    >>> [round(v, 9) + 0.0 for v in quat_to_zyx_deg((math.cos(0.25), 0.0, 0.0, math.sin(0.25)))]
    [28.647889757, 0.0, 0.0]
    """
    w, x, y, z = q
    sb = max(-1.0, min(1.0, -2.0 * (x * z - w * y)))  # −R20
    b = math.asin(sb)
    if abs(abs(sb) - 1.0) < 1e-9:
        # Gimbal lock, as rot_to_zyx_deg: C = 0 and A from R01, R11.
        a = math.atan2(-2.0 * (x * y - w * z), 1.0 - 2.0 * (x * x + z * z))
        c = 0.0
    else:
        a = math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))  # R10, R00
        c = math.atan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))  # R21, R22
    return math.degrees(a), math.degrees(b), math.degrees(c)


def pose_to_matrix(pose: Vec | tuple[float, ...] | list[float]) -> Vec:
    """4×4 transform from a pose (x, y, z mm, a, b, c deg)."""
    x, y, z, a, b, c = (float(v) for v in pose)
    T = np.eye(4)
    T[:3, :3] = rot_zyx_deg(a, b, c)
    T[:3, 3] = (x, y, z)
    return T


def matrix_to_pose(T: Vec) -> Vec:
    """Pose (x, y, z mm, a, b, c deg) of a 4×4 transform."""
    a, b, c = rot_to_zyx_deg(T[:3, :3])
    return np.array([T[0, 3], T[1, 3], T[2, 3], a, b, c])


def invert(T: Vec) -> Vec:
    """Inverse of a rigid transform without a general matrix inverse."""
    Ti = np.eye(4)
    R = T[:3, :3]
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ T[:3, 3]
    return Ti


# Quaternions are (w, x, y, z) tuples of floats, scalar first as the tracker sends them (AT960,
# ADS).  These run every cycle in the estimator: plain floats, no arrays.
Quat = tuple[float, float, float, float]


def quat_mul(p: tuple[float, ...], q: tuple[float, ...]) -> Quat:
    """Hamilton product ``p·q`` (apply q, then p).

    >>> quat_mul((0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))  # i·j = k
    (0.0, 0.0, 0.0, 1.0)
    """
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


def quat_rotate(q: tuple[float, ...], v: tuple[float, ...]) -> tuple[float, float, float]:
    """The vector ``v`` rotated by the unit quaternion ``q``: ``quat_wxyz_to_rot(q) @ v`` in floats.

    >>> [round(c, 12) + 0.0 for c in quat_rotate((math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)), (1.0, 0.0, 0.0))]
    [0.0, 1.0, 0.0]
    """
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 u × v with u the vector part; then v' = v + w t + u × t.
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def quat_conj(q: tuple[float, ...]) -> Quat:
    """The inverse rotation of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_log(q: tuple[float, ...]) -> tuple[float, float, float]:
    """Rotation vector (rad) of a unit quaternion, the shorter way (q and −q are one rotation).

    >>> [round(v, 6) for v in quat_log((math.cos(0.25), 0.0, 0.0, -math.sin(0.25)))]
    [0.0, 0.0, -0.5]
    """
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(n, w) / n
    return (k * x, k * y, k * z)


def quat_exp(rx: float, ry: float, rz: float) -> Quat:
    """Unit quaternion of the rotation vector (rx, ry, rz) in rad; :func:`quat_log`'s inverse."""
    th = math.sqrt(rx * rx + ry * ry + rz * rz)
    if th < 1e-12:
        return (1.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    s = math.sin(0.5 * th) / th
    return (math.cos(0.5 * th), s * rx, s * ry, s * rz)


def quat_wxyz_to_rot(q: Vec | tuple[float, float, float, float]) -> Vec:
    """Rotation matrix of a unit quaternion (w, x, y, z); normalises first."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError(f"quaternion has no direction: {q!r}")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rot_to_quat_wxyz(R: Vec) -> Vec:
    """Unit quaternion (w, x, y, z) with w ≥ 0 of a rotation matrix (Shepperd's method)."""
    tr = float(R[0, 0] + R[1, 1] + R[2, 2])
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2.0
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2.0
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2.0
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def wrap_deg(angle_deg: float) -> float:
    """Angle wrapped into (-180, 180] degrees, so differences never jump by 360°.

    >>> wrap_deg(190.0), wrap_deg(-180.0)
    (-170.0, 180.0)
    """
    w = math.fmod(angle_deg + 180.0, 360.0)
    if w <= 0.0:
        w += 360.0
    return w - 180.0


def pose_error(setpoint: Vec, measured: Vec) -> Vec:
    """Setpoint − measured, in the base frame: mm for xyz, wrapped degrees for ABC.

    For the small angle errors the controller sees (well under a degree) the ABC difference is a
    good first-order error; wrapping keeps ±180° from producing a 360° "error".
    """
    e = np.asarray(setpoint, dtype=float) - np.asarray(measured, dtype=float)
    for i in (3, 4, 5):
        e[i] = wrap_deg(float(e[i]))
    return e
