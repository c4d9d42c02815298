# No work: returns q. At most 10 %.
# expect-fail: test_qp_is_optimal test_qp_respects_limits_near_them test_qp_custom_limits_and_weights test_closed_loop_never_crosses_limits test_closed_loop_converges test_rejects_q_outside_limits
def qp_control(q, td, rd, alpha=0.999, lam=0.01, eta=4.0, q_min=Q_MIN, q_max=Q_MAX):
    return np.asarray(q, dtype=float)
