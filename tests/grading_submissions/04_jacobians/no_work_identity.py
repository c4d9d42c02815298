# No work: every function returns (a copy of) its first argument. At most 10 % of the marks.
# expect-fail: test_pose_translation test_pose_quaternion test_translation_jacobian_matches_reference test_translation_jacobian_finite_differences test_rotation_jacobian_matches_reference test_rotation_jacobian_finite_differences test_rotation_jacobian_keeps_unit_norm
def pose_translation(q):
    return np.asarray(q, dtype=float)


def pose_quaternion(q):
    return np.asarray(q, dtype=float)


def translation_jacobian(q):
    return np.asarray(q, dtype=float)


def rotation_jacobian(q):
    return np.asarray(q, dtype=float)
