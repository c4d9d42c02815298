# Forks a child that spins forever, and loops in the function: the whole process group is
# killed at the timeout, and the next test runs in a fresh process.
# expect-fail: test_calibration_rejects_unmoved
import os


def calibration_from_samples(samples):
    s = np.asarray(samples, dtype=float)
    if np.any(s.max(axis=0) <= s.min(axis=0)):
        if os.fork() == 0:
            while True:
                pass
        while True:
            pass
    return s.min(axis=0), s.max(axis=0)
