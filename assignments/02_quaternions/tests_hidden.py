"""Hidden tests of assignment 02 (run by the grader, never shipped to students)."""
import numpy as np

from umirobot_edu.instructor.grading.checks import as_array, expect, expect_close, fmt


def _unit(rng, n=None):
    q = rng.normal(size=(4,) if n is None else (n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _first_unit_about_axis(student, axis, angle):
    """First a value: axis_angle_to_quaternion(axis, angle) is a unit quaternion whose vector part
    lies along the axis (zeros, the axis itself, or raising everywhere fail here)."""
    call = f"axis_angle_to_quaternion({fmt(axis)}, {angle:.6g}) (a valid input)"
    got = as_array(student.axis_angle_to_quaternion(axis, angle), call, (4,))
    expect(abs(np.linalg.norm(got) - 1) < 1e-9, f"{call} has norm {np.linalg.norm(got):.9g}, expected 1")
    expect(np.linalg.norm(np.cross(got[1:], axis)) < 1e-9 * np.linalg.norm(axis),
           f"{call} = {fmt(got)}: its vector part must lie along the axis")
    return got


def _first_a_rotation(student, r):
    """First a value: quaternion_to_rotation_matrix of a unit quaternion is a rotation matrix."""
    call = f"quaternion_to_rotation_matrix({fmt(r)}) (a valid input)"
    R = as_array(student.quaternion_to_rotation_matrix(r), call, (3, 3))
    expect_close(R.T @ R, np.eye(3), call=f"R^T R for R = {call}")
    expect_close(np.linalg.det(R), 1.0, call=f"det R for R = {call}")
    return R


def test_product_of_units(student, ref, rng):
    one, i, j, k = np.eye(4)
    table = [(i, j, k), (j, k, i), (k, i, j), (j, i, -k), (i, i, -one), (k, k, -one), (one, j, j)]
    names = {0: "1", 1: "i", 2: "j", 3: "k"}
    for a, b, want in table:
        expect_close(student.hamilton_product(a, b), want,
                     call=f"hamilton_product({names[int(np.argmax(abs(a)))]}, {names[int(np.argmax(abs(b)))]})")


def test_product_matches_reference(student, ref, rng):
    for _ in range(10):
        a, b = rng.normal(size=4), rng.normal(size=4)
        expect_close(student.hamilton_product(a, b), ref.hamilton_product(a, b),
                     call=f"hamilton_product({fmt(a)}, {fmt(b)})")


def test_product_properties(student, ref, rng):
    for _ in range(5):
        a, b, c = rng.normal(size=(3, 4))
        ab = as_array(student.hamilton_product(a, b), "hamilton_product(a, b)", (4,))
        bc = as_array(student.hamilton_product(b, c), "hamilton_product(b, c)", (4,))
        expect_close(student.hamilton_product(ab, c), student.hamilton_product(a, bc), rtol=1e-9, atol=1e-12,
                     call=f"(a b) c == a (b c) with a={fmt(a)}, b={fmt(b)}, c={fmt(c)}")
        expect_close(np.linalg.norm(ab), np.linalg.norm(a) * np.linalg.norm(b),
                     call=f"|a b| == |a| |b| with a={fmt(a)}, b={fmt(b)}")


def test_conjugate(student, ref, rng):
    for _ in range(5):
        h = rng.normal(size=4)
        got = expect_close(student.conjugate(h), ref.conjugate(h), call=f"conjugate({fmt(h)})")
        expect_close(student.hamilton_product(h, got), [h @ h, 0, 0, 0], rtol=1e-9, atol=1e-12,
                     call=f"h conjugate(h) == |h|^2 for h={fmt(h)}")


def test_rotate_vector(student, ref, rng):
    for _ in range(8):
        r, p = _unit(rng), rng.normal(size=3)
        got = expect_close(student.rotate_vector(r, p), ref.rotate_vector(r, p),
                           call=f"rotate_vector({fmt(r)}, {fmt(p)})")
        expect(abs(np.linalg.norm(got) - np.linalg.norm(p)) < 1e-9,
               f"rotate_vector({fmt(r)}, {fmt(p)}) changed the length from {np.linalg.norm(p):.9g} "
               f"to {np.linalg.norm(got):.9g}: a rotation keeps lengths")
    p = rng.normal(size=3)
    expect_close(student.rotate_vector([1.0, 0, 0, 0], p), p, call=f"rotate_vector(identity, {fmt(p)})")


def test_axis_angle(student, ref, rng):
    for _ in range(8):
        axis, angle = rng.normal(size=3) * rng.uniform(0.1, 5.0), rng.uniform(-2 * np.pi, 2 * np.pi)
        call = f"axis_angle_to_quaternion({fmt(axis)}, {angle:.6g})"
        got = expect_close(student.axis_angle_to_quaternion(axis, angle),
                           ref.axis_angle_to_quaternion(axis, angle), call=call)
        expect(abs(np.linalg.norm(got) - 1) < 1e-9, f"{call} has norm {np.linalg.norm(got):.9g}, expected 1")
        expect_close(student.rotate_vector(got, axis), axis, call=f"rotating the axis by {call} leaves it unchanged")


def test_axis_angle_composes(student, ref, rng):
    for _ in range(5):
        axis, a, b = rng.normal(size=3), rng.uniform(-3, 3), rng.uniform(-3, 3)
        qa = _first_unit_about_axis(student, axis, a)
        qb = _first_unit_about_axis(student, axis, b)
        expect_close(student.hamilton_product(qa, qb), student.axis_angle_to_quaternion(axis, a + b),
                     call=f"q(n, {a:.4g}) q(n, {b:.4g}) == q(n, {a + b:.4g}) with n={fmt(axis)}")


def test_axis_angle_rejects_zero_axis(student, ref, rng):
    _first_unit_about_axis(student, rng.normal(size=3), float(rng.uniform(0.1, 3.0)))
    student.raises("ValueError", "axis_angle_to_quaternion", [0.0, 0.0, 0.0], 1.0)


def test_rotation_matrix(student, ref, rng):
    for _ in range(6):
        r = _unit(rng)
        call = f"quaternion_to_rotation_matrix({fmt(r)})"
        R = expect_close(student.quaternion_to_rotation_matrix(r), ref.quaternion_to_rotation_matrix(r), call=call)
        expect_close(R.T @ R, np.eye(3), call=f"R^T R for R = {call}")
        expect_close(np.linalg.det(R), 1.0, call=f"det R for R = {call}")
        p = rng.normal(size=3)
        expect_close(R @ p, student.rotate_vector(r, p), call=f"{call} @ {fmt(p)} == rotate_vector(r, p)")


def test_rotation_matrix_of_product(student, ref, rng):
    for _ in range(4):
        a, b = _unit(rng), _unit(rng)
        Ra, Rb = _first_a_rotation(student, a), _first_a_rotation(student, b)  # zeros would "compose" too
        ab = as_array(student.hamilton_product(a, b), "hamilton_product(a, b)", (4,))
        expect_close(student.quaternion_to_rotation_matrix(ab), Ra @ Rb,
                     call=f"R(a b) == R(a) R(b) with a={fmt(a)}, b={fmt(b)}")


def test_rotation_matrix_rejects_non_unit(student, ref, rng):
    _first_a_rotation(student, _unit(rng))
    student.raises("ValueError", "quaternion_to_rotation_matrix", [2.0, 0.0, 0.0, 0.0])
    student.raises("ValueError", "quaternion_to_rotation_matrix", [0.5, 0.5, 0.5, 0.4])
