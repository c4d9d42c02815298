# Ana works component by component, with the math module where a scalar will do.
# base: student
# expect-fail: none
import math


def hamilton_product(a, b):
    p0, p1, p2, p3 = (float(t) for t in a)
    q0, q1, q2, q3 = (float(t) for t in b)
    real = p0 * q0 - (p1 * q1 + p2 * q2 + p3 * q3)
    first = p0 * q1 + q0 * p1 + (p2 * q3 - p3 * q2)
    second = p0 * q2 + q0 * p2 + (p3 * q1 - p1 * q3)
    third = p0 * q3 + q0 * p3 + (p1 * q2 - p2 * q1)
    return np.array([real, first, second, third])


def conjugate(h):
    out = np.array(h, dtype=float)
    out[1:] *= -1.0
    return out


def rotate_vector(r, p):
    as_quaternion = np.array([0.0, float(p[0]), float(p[1]), float(p[2])])
    turned = hamilton_product(r, hamilton_product(as_quaternion, conjugate(r)))
    return turned[1:]


def axis_angle_to_quaternion(axis, angle):
    ax, ay, az = (float(t) for t in axis)
    size = math.sqrt(ax * ax + ay * ay + az * az)
    if size < 1e-12 or not math.isfinite(size):
        raise ValueError("I need a rotation axis that is not zero")
    s = math.sin(angle / 2.0) / size
    return np.array([math.cos(angle / 2.0), s * ax, s * ay, s * az])


def quaternion_to_rotation_matrix(r):
    q = np.array(r, dtype=float)
    if not math.isclose(float(np.sqrt(q @ q)), 1.0, abs_tol=1e-6):
        raise ValueError("only a unit quaternion is a rotation")
    w, v = q[0], q[1:]
    skew = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return (w * w - v @ v) * np.eye(3) + 2.0 * np.outer(v, v) + 2.0 * w * skew
