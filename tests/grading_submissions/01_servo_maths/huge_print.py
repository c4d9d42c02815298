# Prints megabytes on every call and at the top level, but computes correctly: full marks.
# expect-fail: none
print("x" * 20_000_000)
_correct_degrees_to_pulse_us = degrees_to_pulse_us


def degrees_to_pulse_us(degrees):
    print("y" * 1_000_000)
    return _correct_degrees_to_pulse_us(degrees)
