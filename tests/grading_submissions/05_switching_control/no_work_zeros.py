# No work: every function returns zeros of the right shape. At most 10 % of the marks.
# expect-fail: test_translation_error test_switching_error_matches_reference test_switching_error_picks_the_smaller test_hamilton_minus test_rotation_error_jacobian test_pinv_control_matches_reference test_pinv_control_converges
def translation_error(t, td):
    return np.zeros(4)


def switching_rotation_error(r, rd):
    return np.zeros(4)


def hamilton_minus(b):
    return np.zeros((4, 4))


def rotation_error_jacobian(Jr, rd):
    return np.zeros((4, 5))


def pinv_control(q, td, rd, eta=4.0):
    return np.zeros(5)
