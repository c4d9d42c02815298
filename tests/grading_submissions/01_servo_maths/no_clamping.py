# Maps correctly but never clamps: targets beyond the joint limits reach the arm.
# expect-fail: test_pot_target_never_crosses_limits
def pot_to_joint_target(volts, v_min, v_max, q_min=-np.pi / 2, q_max=np.pi / 2):
    v, lo, hi = np.asarray(volts, float), np.asarray(v_min, float), np.asarray(v_max, float)
    if np.any(hi <= lo) or np.any(np.asarray(q_max) <= np.asarray(q_min)):
        raise ValueError("bad calibration")
    return q_min + (v - lo) / (hi - lo) * (np.asarray(q_max) - q_min)
