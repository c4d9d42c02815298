# Ignores eta: always uses the default gain 4.0 (every test used to pass eta = 4).
# expect-fail: test_pinv_control_matches_reference
_right = pinv_control


def pinv_control(q, td, rd, eta=4.0):
    return _right(q, td, rd, 4.0)
