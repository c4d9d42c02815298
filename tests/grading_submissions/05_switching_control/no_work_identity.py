# No work: every function returns (a copy of) its first argument. At most 10 % of the marks.
# expect-fail: test_translation_error test_switching_error_matches_reference test_switching_error_picks_the_smaller test_hamilton_minus test_rotation_error_jacobian test_pinv_control_matches_reference test_pinv_control_converges
def translation_error(t, td):
    return np.asarray(t, dtype=float)


def switching_rotation_error(r, rd):
    return np.asarray(r, dtype=float)


def hamilton_minus(b):
    return np.eye(4)


def rotation_error_jacobian(Jr, rd):
    return np.asarray(Jr, dtype=float)


def pinv_control(q, td, rd, eta=4.0):
    return np.asarray(q, dtype=float)
