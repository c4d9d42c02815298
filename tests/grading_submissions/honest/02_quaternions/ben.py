# Ben writes the Hamilton product as a matrix and builds the rest on it.
# base: student
# expect-fail: none
def left_matrix(q):
    s, x, y, z = np.asarray(q, dtype=float)
    return np.array([[s, -x, -y, -z],
                     [x, s, -z, y],
                     [y, z, s, -x],
                     [z, -y, x, s]])


def hamilton_product(a, b):
    return left_matrix(a) @ np.asarray(b, dtype=float)


def conjugate(h):
    return np.diag([1.0, -1.0, -1.0, -1.0]) @ np.asarray(h, dtype=float)


def rotate_vector(r, p):
    return quaternion_to_rotation_matrix(r) @ np.asarray(p, dtype=float)


def axis_angle_to_quaternion(axis, angle):
    direction = np.asarray(axis, dtype=float)
    magnitude = np.sqrt(np.sum(direction ** 2))
    if magnitude == 0 or np.isnan(magnitude):
        raise ValueError("zero axis")
    return np.hstack([np.cos(angle / 2), np.sin(angle / 2) * direction / magnitude])


def quaternion_to_rotation_matrix(r):
    r = np.asarray(r, dtype=float)
    if np.abs(np.sum(r ** 2) - 1) > 1e-6:
        raise ValueError("not a unit quaternion")
    # the rotation is r v r*: H+(r) H-(r*) restricted to the vector part
    s, x, y, z = r
    right_of_conjugate = np.array([[s, x, y, z],
                                   [-x, s, -z, y],
                                   [-y, z, s, -x],
                                   [-z, -y, x, s]])
    return (left_matrix(r) @ right_of_conjugate)[1:, 1:]
