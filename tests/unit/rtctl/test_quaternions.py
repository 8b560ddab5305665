"""The quaternion helpers (rtctl.geometry), shared by the estimator and the tracker emulator."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from rtctl.geometry import (
    quat_conj,
    quat_exp,
    quat_log,
    quat_mul,
    quat_rotate,
    quat_to_zyx_deg,
    quat_wxyz_to_rot,
    rot_to_quat_wxyz,
    rot_to_zyx_deg,
    rot_zyx_deg,
    wrap_deg,
)

angle = st.floats(-3.0, 3.0, allow_nan=False)  # a rotation vector's components, |r| < π
vec = st.tuples(angle, angle, angle).filter(lambda r: math.dist(r, (0, 0, 0)) < 3.1)


@given(vec)
def test_log_undoes_exp(r: tuple[float, float, float]) -> None:
    assert np.allclose(quat_log(quat_exp(*r)), r, atol=1e-9)


@given(vec, vec)
def test_product_is_the_composed_rotation(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> None:
    p, q = quat_exp(*a), quat_exp(*b)
    assert np.allclose(quat_wxyz_to_rot(quat_mul(p, q)), quat_wxyz_to_rot(p) @ quat_wxyz_to_rot(q), atol=1e-9)
    assert np.allclose(quat_mul(quat_conj(p), p), (1.0, 0.0, 0.0, 0.0), atol=1e-12)


@given(vec)
def test_log_takes_the_short_way_for_either_sign(r: tuple[float, float, float]) -> None:
    q = quat_exp(*r)
    assert np.allclose(quat_log(tuple(-v for v in q)), r, atol=1e-9)  # -q: the same rotation


def test_matrix_round_trip_keeps_w_non_negative() -> None:
    q = quat_exp(0.0, 0.0, 3.0)
    back = rot_to_quat_wxyz(quat_wxyz_to_rot(q))
    assert back[0] >= 0 and np.allclose(back, q, atol=1e-12)


@given(vec, st.tuples(*(st.floats(-2000.0, 2000.0),) * 3))
def test_rotating_a_vector_is_the_matrix_product(r: tuple[float, float, float], v: tuple[float, ...]) -> None:
    q = quat_exp(*r)
    assert np.allclose(quat_rotate(q, v), quat_wxyz_to_rot(q) @ np.array(v), rtol=0, atol=1e-9)


@given(vec)
def test_kuka_angles_of_a_quaternion_are_the_matrix_ones(r: tuple[float, float, float]) -> None:
    q = quat_exp(*r)
    a, b, c = quat_to_zyx_deg(q)
    # The same rotation (near B = ±90° the angles themselves are ill-conditioned, see below) ...
    assert np.allclose(rot_zyx_deg(a, b, c), quat_wxyz_to_rot(q), rtol=0, atol=1e-7)
    # ... and away from it the same angles as from the matrix.
    if abs(b) < 89.0:
        off = [wrap_deg(u - w) for u, w in zip((a, b, c), rot_to_zyx_deg(quat_wxyz_to_rot(q)))]
        assert np.allclose(off, 0.0, rtol=0, atol=1e-7)  # wrapped: +180° and −180° are one angle


def test_kuka_angles_at_gimbal_lock_are_the_matrix_ones() -> None:
    for a_rad in (0.0, 0.3, -1.2):  # B = +90° and −90°, with some A
        for b_rad in (math.pi / 2, -math.pi / 2):
            q = quat_mul(quat_exp(0.0, 0.0, a_rad), quat_exp(0.0, b_rad, 0.0))
            # asin at ±1 turns a rounding of 1e-16 in sin B into 1e-6° in B: both are B = ±90°.
            assert np.allclose(quat_to_zyx_deg(q), rot_to_zyx_deg(quat_wxyz_to_rot(q)), rtol=0, atol=1e-5)
