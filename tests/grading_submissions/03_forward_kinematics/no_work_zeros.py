# No work: every function returns zeros of the right shape. At most 10 % of the marks.
# expect-fail: test_dh_transform_is_the_product test_dh_transform_matches_reference test_fkine_home test_fkine_random_configurations test_fkine_rejects_wrong_shape test_quaternion_from_random_matrices test_quaternion_of_half_turns test_pose
def dh_transform(theta, d, a, alpha):
    return np.zeros((4, 4))


def umirobot_fkine(q):
    return np.zeros((4, 4))


def rotation_matrix_to_quaternion(R):
    return np.zeros(4)


def umirobot_pose(q):
    return (np.zeros(3), np.zeros(4))
