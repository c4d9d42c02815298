# Divides by 1024 and checks no ranges: wrong volts, and bad inputs go through.
# expect-fail: test_counts_to_volts test_counts_rejects_out_of_range test_pulse_rejects_out_of_range
def counts_to_volts(counts):
    return 5.0 * np.asarray(counts, dtype=float) / 1024.0


def degrees_to_pulse_us(degrees):
    return 544.0 + (np.asarray(degrees, dtype=float) + 90.0) / 180.0 * 1856.0


def pulse_us_to_degrees(pulse_us):
    return 180.0 * (np.asarray(pulse_us, dtype=float) - 544.0) / 1856.0 - 90.0
