# No work: every function raises ValueError (which would pass a bare "rejects bad input" test).
# At most 10 % of the marks.
# expect-fail: test_dh_transform_is_the_product test_dh_transform_matches_reference test_fkine_home test_fkine_random_configurations test_fkine_rejects_wrong_shape test_quaternion_from_random_matrices test_quaternion_of_half_turns test_pose
def dh_transform(theta, d, a, alpha):
    raise ValueError("not done")


def umirobot_fkine(q):
    raise ValueError("not done")


def rotation_matrix_to_quaternion(R):
    raise ValueError("not done")


def umirobot_pose(q):
    raise ValueError("not done")
