# Uses only the trace formula: fails near half turns (w ~ 0), fine elsewhere.
# expect-fail: test_quaternion_of_half_turns
def rotation_matrix_to_quaternion(R):
    R = np.asarray(R, dtype=float)
    w = 0.5 * np.sqrt(max(1.0 + np.trace(R), 0.0))
    s = 4.0 * max(w, 1e-300)
    return np.array([w, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
