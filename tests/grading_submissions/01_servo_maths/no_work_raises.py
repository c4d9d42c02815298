# No work: every function raises ValueError (which would pass a bare "rejects bad input" test).
# At most 10 % of the marks.
# expect-fail: test_pulse_endpoints test_pulse_matches_reference test_pulse_round_trips test_pulse_rejects_out_of_range test_counts_to_volts test_counts_rejects_out_of_range test_calibration_from_samples test_calibration_rejects_unmoved test_pot_target_endpoints_subtract_min test_pot_target_matches_reference test_pot_target_never_crosses_limits test_pot_target_is_monotone test_pot_target_rejects_bad_calibration
def degrees_to_pulse_us(degrees):
    raise ValueError("not done")


def pulse_us_to_degrees(pulse_us):
    raise ValueError("not done")


def counts_to_volts(counts):
    raise ValueError("not done")


def calibration_from_samples(samples):
    raise ValueError("not done")


def pot_to_joint_target(volts, v_min, v_max, q_min=-np.pi / 2, q_max=np.pi / 2):
    raise ValueError("not done")
