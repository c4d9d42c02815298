# No work: every function returns zeros of the right shape. At most 10 % of the marks.
# expect-fail: test_product_of_units test_product_matches_reference test_product_properties test_conjugate test_rotate_vector test_axis_angle test_axis_angle_composes test_axis_angle_rejects_zero_axis test_rotation_matrix test_rotation_matrix_of_product test_rotation_matrix_rejects_non_unit
def hamilton_product(a, b):
    return np.zeros(4)


def conjugate(h):
    return np.zeros(4)


def rotate_vector(r, p):
    return np.zeros(3)


def axis_angle_to_quaternion(axis, angle):
    return np.zeros(4)


def quaternion_to_rotation_matrix(r):
    return np.zeros((3, 3))
