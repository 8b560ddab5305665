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
    quat_wxyz_to_rot,
    rot_to_quat_wxyz,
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
