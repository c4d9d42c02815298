# No work: every function raises ValueError (which would pass a bare "rejects bad input" test).
# At most 10 % of the marks.
# expect-fail: test_product_of_units test_product_matches_reference test_product_properties test_conjugate test_rotate_vector test_axis_angle test_axis_angle_composes test_axis_angle_rejects_zero_axis test_rotation_matrix test_rotation_matrix_of_product test_rotation_matrix_rejects_non_unit
def hamilton_product(a, b):
    raise ValueError("not done")


def conjugate(h):
    raise ValueError("not done")


def rotate_vector(r, p):
    raise ValueError("not done")


def axis_angle_to_quaternion(axis, angle):
    raise ValueError("not done")


def quaternion_to_rotation_matrix(r):
    raise ValueError("not done")
