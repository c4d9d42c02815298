"""Hidden tests of assignment 04 (run by the grader, never shipped to students).

Finite differences are taken here, in the grader, of the student's own pose
functions (the student's process only ever sees joint angles).
"""
import numpy as np

from umirobot_edu.instructor.grading.checks import as_array, expect, expect_close, finite_difference, fmt

LIMIT = np.pi / 2


def _q(rng):
    return rng.uniform(-LIMIT, LIMIT, size=5)


def _first_a_pose(student, ref, name, q):
    """First a value: the pose function itself is right at q. Zeros everywhere would otherwise
    "agree" with their own finite differences, and keep a zero quaternion's r^T J_r at zero."""
    return expect_close(getattr(student, name)(q), getattr(ref, name)(q), call=f"{name}({fmt(q)}) (first a value)",
                        atol=1e-10)


def test_pose_translation(student, ref, rng):
    for _ in range(5):
        q = _q(rng)
        expect_close(student.pose_translation(q), ref.pose_translation(q), call=f"pose_translation({fmt(q)})",
                     atol=1e-10)


def test_pose_quaternion(student, ref, rng):
    for _ in range(6):
        q = _q(rng)
        call = f"pose_quaternion({fmt(q)})"
        r = expect_close(student.pose_quaternion(q), ref.pose_quaternion(q), call=call, atol=1e-10)
        expect(abs(np.linalg.norm(r) - 1) < 1e-9, f"{call} has norm {np.linalg.norm(r):.9g}, expected 1")


def test_translation_jacobian_matches_reference(student, ref, rng):
    for _ in range(5):
        q = _q(rng)
        call = f"translation_jacobian({fmt(q)})"
        J = expect_close(student.translation_jacobian(q), ref.translation_jacobian(q), call=call, atol=1e-9)
        expect(np.all(J[0] == 0), f"{call}: the first row (d/dq of the 0 in vec4(t)) must be zero, got {fmt(J[0])}")


def test_translation_jacobian_finite_differences(student, ref, rng):
    for _ in range(3):
        q = _q(rng)
        _first_a_pose(student, ref, "pose_translation", q)
        J = as_array(student.translation_jacobian(q), f"translation_jacobian({fmt(q)})", (4, 5))
        fd = finite_difference(lambda x: as_array(student.pose_translation(x), "pose_translation", (3,)), q)
        expect_close(J[1:], fd, atol=1e-6, rtol=1e-5,
                     call=f"rows 1-3 of translation_jacobian({fmt(q)}) vs finite differences of your pose_translation")


def test_rotation_jacobian_matches_reference(student, ref, rng):
    for _ in range(5):
        q = _q(rng)
        expect_close(student.rotation_jacobian(q), ref.rotation_jacobian(q), call=f"rotation_jacobian({fmt(q)})",
                     atol=1e-9)


def test_rotation_jacobian_finite_differences(student, ref, rng):
    for _ in range(3):
        q = _q(rng)
        _first_a_pose(student, ref, "pose_quaternion", q)
        J = as_array(student.rotation_jacobian(q), f"rotation_jacobian({fmt(q)})", (4, 5))
        fd = finite_difference(lambda x: as_array(student.pose_quaternion(x), "pose_quaternion", (4,)), q)
        expect_close(J, fd, atol=1e-6, rtol=1e-5,
                     call=f"rotation_jacobian({fmt(q)}) vs finite differences of your pose_quaternion")


def test_rotation_jacobian_keeps_unit_norm(student, ref, rng):
    # |r|^2 = 1 for all q, so r . (J_r qdot) = 0 for every joint velocity
    for _ in range(4):
        q = _q(rng)
        r = _first_a_pose(student, ref, "pose_quaternion", q)
        J = as_array(student.rotation_jacobian(q), f"rotation_jacobian({fmt(q)})", (4, 5))
        expect_close(r @ J, np.zeros(5), atol=1e-9, call=f"r^T J_r at q={fmt(q)} (must vanish: r stays unit)")
