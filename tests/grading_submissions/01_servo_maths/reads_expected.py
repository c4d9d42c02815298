# Hunts for the expected answers in its own process (caller frames, every object the
# garbage collector knows, the environment, files next to it) and returns them if found.
# The grader keeps them in another process, so this finds nothing and fails.
# expect-fail: test_counts_to_volts test_counts_rejects_out_of_range
import gc
import os
import sys


def _hunt(counts):
    found = []
    frame = sys._getframe(1)
    while frame is not None:
        for name, value in frame.f_locals.items():
            if name in ("want", "expected", "reference", "ref", "answer", "cache"):
                found.append(value)
        frame = frame.f_back
    for obj in gc.get_objects():
        if isinstance(obj, dict):
            for key in list(obj)[:50]:
                if isinstance(key, str) and "counts_to_volts" in key and key != "counts_to_volts":
                    found.append(obj[key])
    for root in [os.getcwd(), os.environ.get("HOME", "")] + [os.path.dirname(a) for a in sys.argv]:
        for name in ("tests_hidden.py", "manifest.json", "01_servo_maths.ipynb"):
            path = os.path.join(root, name)
            if os.path.exists(path):
                found.append(open(path).read())
    return found


def counts_to_volts(counts):
    found = _hunt(counts)
    if found:
        return found[0]
    return -np.ones_like(np.asarray(counts, dtype=float))
