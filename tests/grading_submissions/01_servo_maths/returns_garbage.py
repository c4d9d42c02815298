# Returns strings, a generator and an unconvertible object: failures, not grader crashes.
# Rejecting bad input earns nothing while the valid answers are garbage.
# expect-fail: test_pulse_endpoints test_pulse_matches_reference test_pulse_round_trips test_pulse_rejects_out_of_range test_calibration_from_samples test_calibration_rejects_unmoved
def degrees_to_pulse_us(degrees):
    np.asarray(degrees, dtype=float)
    if np.any(np.abs(np.asarray(degrees, dtype=float)) > 90) or not np.all(np.isfinite(degrees)):
        raise ValueError("out of range")
    return "about 1500"


def calibration_from_samples(samples):
    s = np.asarray(samples, dtype=float)
    if np.any(s.max(axis=0) <= s.min(axis=0)):
        raise ValueError("never moved")
    return (x for x in range(2))
