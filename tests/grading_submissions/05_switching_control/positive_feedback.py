# Sign error in the controller: u = +eta pinv(J) e drives away from the goal.
# expect-fail: test_pinv_control_matches_reference test_pinv_control_converges
_right = pinv_control


def pinv_control(q, td, rd, eta=4.0):
    return -_right(q, td, rd, eta)
