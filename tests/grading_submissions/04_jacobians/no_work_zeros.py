# No work: every function returns zeros of the right shape. At most 10 % of the marks.
# expect-fail: test_pose_translation test_pose_quaternion test_translation_jacobian_matches_reference test_translation_jacobian_finite_differences test_rotation_jacobian_matches_reference test_rotation_jacobian_finite_differences test_rotation_jacobian_keeps_unit_norm
def pose_translation(q):
    return np.zeros(3)


def pose_quaternion(q):
    return np.zeros(4)


def translation_jacobian(q):
    return np.zeros((4, 5))


def rotation_jacobian(q):
    return np.zeros((4, 5))
