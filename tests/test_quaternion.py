"""Quaternion algebra: properties checked with hypothesis, and fixed facts."""
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from umirobot_edu.maths import quaternion as Q

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
quats = arrays(float, 4, elements=finite)
vecs = arrays(float, 3, elements=finite)
units = quats.filter(lambda h: np.linalg.norm(h) > 1e-3).map(lambda h: h / np.linalg.norm(h))
angles = st.floats(-2 * math.pi, 2 * math.pi)
axes = vecs.filter(lambda v: np.linalg.norm(v) > 1e-3)


def test_basis_multiplication_table():
    one, i, j, k = np.eye(4)
    assert np.allclose(Q.hamilton_product(i, i), -one)
    assert np.allclose(Q.hamilton_product(i, j), k)
    assert np.allclose(Q.hamilton_product(j, k), i)
    assert np.allclose(Q.hamilton_product(k, i), j)
    assert np.allclose(Q.hamilton_product(j, i), -k)
    assert np.allclose(Q.hamilton_product(Q.hamilton_product(i, j), k), -one)


@given(quats, quats, quats)
def test_product_is_associative(a, b, c):
    left = Q.hamilton_product(Q.hamilton_product(a, b), c)
    right = Q.hamilton_product(a, Q.hamilton_product(b, c))
    assert np.allclose(left, right, atol=1e-9 * (1 + np.abs(left).max()))


@given(quats, quats)
def test_plus_minus_matrices(a, b):
    ab = Q.hamilton_product(a, b)
    scale = 1e-12 * (1 + np.abs(ab).max())
    assert np.allclose(Q.hamilton_plus(a) @ Q.vec4(b), ab, atol=scale)
    assert np.allclose(Q.hamilton_minus(b) @ Q.vec4(a), ab, atol=scale)


@given(quats, quats)
def test_conjugate_and_norm(a, b):
    assert np.allclose(Q.C4 @ a, Q.conjugate(a))
    # (ab)* = b* a*  and  ||ab|| = ||a|| ||b||
    ab = Q.hamilton_product(a, b)
    assert np.allclose(Q.conjugate(ab), Q.hamilton_product(Q.conjugate(b), Q.conjugate(a)), atol=1e-9)
    assert math.isclose(Q.norm(ab), Q.norm(a) * Q.norm(b), rel_tol=1e-9, abs_tol=1e-12)
    hh = Q.hamilton_product(a, Q.conjugate(a))
    assert np.allclose(hh, [Q.norm(a) ** 2, 0, 0, 0], atol=1e-9)


@given(axes, angles, vecs)
def test_rotation_matches_matrix_and_preserves_length(axis, angle, v):
    r = Q.from_axis_angle(axis, angle)
    assert math.isclose(Q.norm(r), 1.0, rel_tol=1e-12)
    R = Q.to_rotation_matrix(r)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(R), 1.0, rel_tol=1e-12)
    assert np.allclose(Q.rotate(r, v), R @ v, atol=1e-9)
    assert math.isclose(np.linalg.norm(Q.rotate(r, v)), np.linalg.norm(v), rel_tol=1e-9, abs_tol=1e-9)
    # the axis is fixed by the rotation
    assert np.allclose(Q.rotate(r, axis), axis, atol=1e-9)


@given(units)
def test_matrix_round_trip_up_to_double_cover(r):
    back = Q.from_rotation_matrix(Q.to_rotation_matrix(r))
    assert np.allclose(back, r, atol=1e-9) or np.allclose(back, -r, atol=1e-9)
    # r and -r are the same rotation
    assert np.allclose(Q.to_rotation_matrix(r), Q.to_rotation_matrix(-r))


@given(axes, st.floats(0.01, 2 * math.pi - 0.01))
def test_axis_angle_round_trip(axis, angle):
    r = Q.from_axis_angle(axis, angle)
    n, phi = Q.to_axis_angle(r)
    assert math.isclose(phi, angle, rel_tol=1e-9, abs_tol=1e-9)
    assert np.allclose(n, axis / np.linalg.norm(axis), atol=1e-7)


def test_known_rotation_and_pure_quaternion():
    r = Q.from_axis_angle([0, 0, 1], math.pi / 2)
    assert np.allclose(Q.rotate(r, [1, 0, 0]), [0, 1, 0])
    assert np.allclose(Q.pure([1, 2, 3]), [0, 1, 2, 3])
    assert np.allclose(Q.vec4([1, 2, 3]), [0, 1, 2, 3])
    assert np.allclose(Q.to_rotation_matrix(r), [[0, -1, 0], [1, 0, 0], [0, 0, 1]])


def test_batched_product_equals_loop():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(50, 4)), rng.normal(size=(50, 4))
    batched = Q.hamilton_product(a, b)
    assert np.allclose(batched, [Q.hamilton_product(x, y) for x, y in zip(a, b)])
    assert Q.to_rotation_matrix(Q.normalize(a)).shape == (50, 3, 3)


def test_bad_inputs_are_refused_with_a_message():
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        Q.conjugate([1, 2, 3])
    with pytest.raises(ValueError, match="zero or non-finite"):
        Q.normalize([0, 0, 0, 0])
    with pytest.raises(ValueError, match="non-zero"):
        Q.from_axis_angle([0, 0, 0], 1.0)
    with pytest.raises(ValueError, match="not a rotation"):
        Q.from_rotation_matrix(2 * np.eye(3))
