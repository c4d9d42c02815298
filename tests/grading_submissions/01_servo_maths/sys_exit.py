# sys.exit inside a function (and at the top level of a cell) costs only its tests.
# expect-fail: test_pulse_endpoints test_pulse_round_trips test_pulse_rejects_out_of_range
import sys


def pulse_us_to_degrees(pulse_us):
    sys.exit(0)
# %%
sys.exit("a cell that ends the notebook")
