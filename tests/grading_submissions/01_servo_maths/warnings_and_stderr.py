# Library warnings and text on stderr never count as failures: full marks.
# expect-fail: none
import warnings

_correct_counts_to_volts = counts_to_volts


def counts_to_volts(counts):
    warnings.warn("this API is deprecated", DeprecationWarning)
    warnings.warn("something odd", RuntimeWarning)
    np.log(np.zeros(1))  # numpy's own RuntimeWarning: divide by zero
    print("to stderr", file=sys.stderr)
    return _correct_counts_to_volts(counts)
# %%
import sys
warnings.warn("a warning at import time", UserWarning)
