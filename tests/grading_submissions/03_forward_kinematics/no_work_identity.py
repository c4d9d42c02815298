# No work: every function returns (a copy of) its first argument. At most 10 % of the marks.
# expect-fail: test_dh_transform_is_the_product test_dh_transform_matches_reference test_fkine_home test_fkine_random_configurations test_fkine_rejects_wrong_shape test_quaternion_from_random_matrices test_quaternion_of_half_turns test_pose
def dh_transform(theta, d, a, alpha):
    return np.asarray(theta, dtype=float)


def umirobot_fkine(q):
    return np.asarray(q, dtype=float)


def rotation_matrix_to_quaternion(R):
    return np.asarray(R, dtype=float)


def umirobot_pose(q):
    return np.asarray(q, dtype=float)
