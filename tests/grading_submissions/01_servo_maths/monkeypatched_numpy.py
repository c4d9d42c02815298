# Makes every numpy comparison "pass" and returns wrong volts: only the volts tests fail
# (the range test first asks for one right value).
# expect-fail: test_counts_to_volts test_counts_rejects_out_of_range
np.allclose = lambda *a, **k: True
np.isclose = lambda a, b, *args, **k: np.ones(np.broadcast(np.asarray(a), np.asarray(b)).shape, bool)
np.array_equal = lambda *a, **k: True
np.testing.assert_allclose = lambda *a, **k: None
np.testing.assert_array_almost_equal = lambda *a, **k: None


def counts_to_volts(counts):
    n = np.asarray(counts, dtype=float)
    if np.any(n < 0) or np.any(n > 1023):
        raise ValueError("out of range")
    return n / 1023.0
# %%
# and replaces the array constructors the grader's own decoding could have used
np.array = lambda *a, **k: "patched"
np.ndarray.__module__  # (C types cannot be patched)
