# No work: every function raises ValueError (which would pass a bare "rejects bad input" test).
# At most 10 % of the marks.
# expect-fail: test_pose_translation test_pose_quaternion test_translation_jacobian_matches_reference test_translation_jacobian_finite_differences test_rotation_jacobian_matches_reference test_rotation_jacobian_finite_differences test_rotation_jacobian_keeps_unit_norm
def pose_translation(q):
    raise ValueError("not done")


def pose_quaternion(q):
    raise ValueError("not done")


def translation_jacobian(q):
    raise ValueError("not done")


def rotation_jacobian(q):
    raise ValueError("not done")
