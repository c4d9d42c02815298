# One sign error in a helper: translation_error returns vec4(td - t). pinv_control itself is right, so
# its comparison (which accepts u built from the student's own helpers) passes; the closed loop cannot,
# and its feedback names translation_error.
# expect-fail: test_translation_error test_pinv_control_converges
def translation_error(t, td):
    return np.concatenate([[0.0], np.asarray(td, dtype=float) - np.asarray(t, dtype=float)])
