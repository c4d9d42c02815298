# No work: every function returns (a copy of) its first argument. At most 10 % of the marks.
# expect-fail: test_product_of_units test_product_matches_reference test_product_properties test_conjugate test_rotate_vector test_axis_angle test_axis_angle_composes test_axis_angle_rejects_zero_axis test_rotation_matrix test_rotation_matrix_of_product test_rotation_matrix_rejects_non_unit
def hamilton_product(a, b):
    return np.asarray(a, dtype=float)


def conjugate(h):
    return np.asarray(h, dtype=float)


def rotate_vector(r, p):
    return np.asarray(r, dtype=float)


def axis_angle_to_quaternion(axis, angle):
    return np.asarray(axis, dtype=float)


def quaternion_to_rotation_matrix(r):
    return np.asarray(r, dtype=float)
