"""Hidden tests of assignment 03 (run by the grader, never shipped to students).

Independent checks are computed here from elementary rotations, so they do not
rely on the instructor's formula; ``ref`` is the instructor solution.
"""
import numpy as np

from umirobot_edu.instructor.grading.checks import as_array, expect, expect_close, expect_close_up_to_sign, fmt

LIMIT = np.pi / 2


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def _trans(x, z):
    T = np.eye(4)
    T[0, 3], T[2, 3] = x, z
    return T


def _quat_to_matrix(r):
    w, x, y, z = r / np.linalg.norm(r)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_dh_transform_is_the_product(student, ref, rng):
    for _ in range(8):
        theta, d, a, alpha = rng.uniform(-np.pi, np.pi), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), \
            rng.uniform(-np.pi, np.pi)
        want = _rz(theta) @ _trans(0, d) @ _trans(a, 0) @ _rx(alpha)
        expect_close(student.dh_transform(theta, d, a, alpha), want, atol=1e-12,
                     call=f"dh_transform({theta:.6g}, {d:.6g}, {a:.6g}, {alpha:.6g})")


def test_dh_transform_matches_reference(student, ref, rng):
    for theta, d, a, alpha in [(0, 0, 0, 0), (np.pi / 2, 0.1, 0.0, -np.pi / 2), (0.3, 0.0, 0.0813, np.pi)]:
        expect_close(student.dh_transform(theta, d, a, alpha), ref.dh_transform(theta, d, a, alpha),
                     call=f"dh_transform({theta:.6g}, {d:.6g}, {a:.6g}, {alpha:.6g})", atol=1e-12)


def test_fkine_home(student, ref, rng):
    T = as_array(student.umirobot_fkine(np.zeros(5)), "umirobot_fkine(zeros(5))", (4, 4))
    expect_close(T[:3, 3], [0.16519, 0.0, 0.1058], call="umirobot_fkine(zeros(5))[:3, 3]", atol=1e-6)
    expect_close(T, ref.umirobot_fkine(np.zeros(5)), call="umirobot_fkine(zeros(5))", atol=1e-12)


def test_fkine_random_configurations(student, ref, rng):
    for _ in range(10):
        q = rng.uniform(-LIMIT, LIMIT, size=5)
        call = f"umirobot_fkine({fmt(q)})"
        T = expect_close(student.umirobot_fkine(q), ref.umirobot_fkine(q), call=call, atol=1e-10)
        expect_close(T[:3, :3].T @ T[:3, :3], np.eye(3), call=f"R^T R of {call}", atol=1e-10)
        expect_close(T[3], [0, 0, 0, 1], call=f"bottom row of {call}")


def test_fkine_rejects_wrong_shape(student, ref, rng):
    # first a value: a valid q gives a rigid transform (raising for every q must not earn this test)
    q = rng.uniform(-LIMIT, LIMIT, size=5)
    call = f"umirobot_fkine({fmt(q)}) (a valid input)"
    T = as_array(student.umirobot_fkine(q), call, (4, 4))
    expect_close(T[:3, :3].T @ T[:3, :3], np.eye(3), call=f"R^T R of {call}", atol=1e-10)
    expect_close(np.linalg.det(T[:3, :3]), 1.0, call=f"det R of {call}", atol=1e-10)
    expect_close(T[3], [0, 0, 0, 1], call=f"bottom row of {call}")
    student.raises("ValueError", "umirobot_fkine", np.zeros(4))
    student.raises("ValueError", "umirobot_fkine", np.zeros((2, 5)))


def test_quaternion_from_random_matrices(student, ref, rng):
    # the one rule (notebook section 3): r and -r are the same rotation, either sign is accepted
    for _ in range(10):
        r = rng.normal(size=4)
        r /= np.linalg.norm(r)
        R = _quat_to_matrix(r)
        got = expect_close_up_to_sign(student.rotation_matrix_to_quaternion(R), r,
                                      call=f"rotation_matrix_to_quaternion(R of {fmt(r)})", atol=1e-9)
        expect(abs(np.linalg.norm(got) - 1) < 1e-9, "rotation_matrix_to_quaternion must return a unit quaternion")


def test_quaternion_of_half_turns(student, ref, rng):
    axes = [np.array(v, float) for v in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [0, 1, -1])]
    axes.append(rng.normal(size=3))
    for n in axes:
        n = n / np.linalg.norm(n)
        for angle in (np.pi, np.pi - 1e-7, 0.0):
            r = np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * n])
            expect_close_up_to_sign(student.rotation_matrix_to_quaternion(_quat_to_matrix(r)), r, atol=1e-7,
                                    call=f"rotation_matrix_to_quaternion(rotation by {angle:.8g} rad about {fmt(n)})")


def test_pose(student, ref, rng):
    for _ in range(6):
        q = rng.uniform(-LIMIT, LIMIT, size=5)
        call = f"umirobot_pose({fmt(q)})"
        got = student.umirobot_pose(q)
        expect(isinstance(got, (tuple, list)) and len(got) == 2, f"{call}: expected a pair (t, r), got {fmt(got)}")
        T = ref.umirobot_fkine(q)
        expect_close(got[0], T[:3, 3], call=call + "[0] (translation)", atol=1e-10)
        r = as_array(got[1], call + "[1] (quaternion)", (4,))
        expect(abs(np.linalg.norm(r) - 1) < 1e-9, f"{call}[1] has norm {np.linalg.norm(r):.9g}, expected 1")
        expect_close(_quat_to_matrix(r), T[:3, :3], call=f"the rotation of {call}[1]", atol=1e-9)
