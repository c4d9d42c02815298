# Chen keeps scalar and vector parts apart, as the lecture's equations do.
# base: student
# expect-fail: none
def split(q):
    q = np.asarray(q, dtype=float).reshape(4)
    return q[0], q[1:4]


def hamilton_product(a, b):
    sa, va = split(a)
    sb, vb = split(b)
    scalar = sa * sb - np.dot(va, vb)
    vector = sa * vb + sb * va + np.cross(va, vb)
    return np.insert(vector, 0, scalar)


def conjugate(h):
    s, v = split(h)
    return np.insert(-v, 0, s)


def rotate_vector(r, p):
    s, v = split(r)
    p = np.asarray(p, dtype=float)
    # r p r* expanded for a unit r: p + 2 s (v x p) + 2 v x (v x p)
    t = 2.0 * np.cross(v, p)
    return p + s * t + np.cross(v, t)


def axis_angle_to_quaternion(axis, angle):
    n = np.asarray(axis, dtype=float)
    if not np.linalg.norm(n) > 0:
        raise ValueError(f"axis {axis} has no direction")
    unit = n / np.linalg.norm(n)
    return np.insert(np.sin(angle * 0.5) * unit, 0, np.cos(angle * 0.5))


def quaternion_to_rotation_matrix(r):
    s, v = split(r)
    if abs(s * s + v @ v - 1.0) > 1e-6:
        raise ValueError(f"|r| = {np.sqrt(s * s + v @ v)}, not 1")
    columns = [rotate_vector(r, e) for e in np.eye(3)]
    return np.column_stack(columns)
