# Solves the unconstrained problem: fine in the middle of the workspace, crosses limits near them.
# expect-fail: test_qp_respects_limits_near_them test_qp_custom_limits_and_weights test_closed_loop_never_crosses_limits test_rejects_q_outside_limits
def qp_control(q, td, rd, alpha=0.999, lam=0.01, eta=4.0, q_min=Q_MIN, q_max=Q_MAX):
    e_t, e_r, Jt, Je = task_errors_and_jacobians(q, td, rd)
    u = cp.Variable(5)
    cost = (alpha * cp.sum_squares(Jt @ u + eta * e_t) + (1 - alpha) * cp.sum_squares(Je @ u + eta * e_r)
            + lam ** 2 * cp.sum_squares(u))
    cp.Problem(cp.Minimize(cost)).solve(solver=cp.CLARABEL)
    return u.value
