# The original UMIRobot host program's bug: v / (max - min) without subtracting min.
# Monotone and rejecting a bad calibration earn nothing while the values are wrong.
# expect-fail: test_pot_target_endpoints_subtract_min test_pot_target_matches_reference test_pot_target_never_crosses_limits test_pot_target_is_monotone test_pot_target_rejects_bad_calibration
def pot_to_joint_target(volts, v_min, v_max, q_min=-np.pi / 2, q_max=np.pi / 2):
    v, lo, hi = np.asarray(volts, float), np.asarray(v_min, float), np.asarray(v_max, float)
    if np.any(hi <= lo) or np.any(np.asarray(q_max) <= np.asarray(q_min)):
        raise ValueError("bad calibration")
    s = v / (hi - lo)
    return np.clip(q_min + s * (np.asarray(q_max) - q_min), q_min, q_max)
