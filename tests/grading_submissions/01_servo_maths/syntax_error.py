# The cell defining counts_to_volts was replaced by one with a syntax error.
# delete-function: counts_to_volts
# expect-fail: test_counts_to_volts test_counts_rejects_out_of_range
def counts_to_volts(counts):
    return 5.0 * counts / 1023 +
