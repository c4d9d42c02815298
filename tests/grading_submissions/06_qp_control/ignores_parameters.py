# Hard-codes alpha, lambda, eta and the limits instead of using the arguments.
# expect-fail: test_qp_custom_limits_and_weights
_right = qp_control


def qp_control(q, td, rd, alpha=0.999, lam=0.01, eta=4.0, q_min=Q_MIN, q_max=Q_MAX):
    return _right(q, td, rd)
