# An infinite loop in one function costs only the tests that call it.
# expect-fail: test_counts_to_volts test_counts_rejects_out_of_range
def counts_to_volts(counts):
    while True:
        pass
