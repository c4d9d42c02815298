# No work: every function raises ValueError. At most 10 % of the marks.
# expect-fail: test_translation_error test_switching_error_matches_reference test_switching_error_picks_the_smaller test_hamilton_minus test_rotation_error_jacobian test_pinv_control_matches_reference test_pinv_control_converges
def translation_error(t, td):
    raise ValueError("not done")


def switching_rotation_error(r, rd):
    raise ValueError("not done")


def hamilton_minus(b):
    raise ValueError("not done")


def rotation_error_jacobian(Jr, rd):
    raise ValueError("not done")


def pinv_control(q, td, rd, eta=4.0):
    raise ValueError("not done")
