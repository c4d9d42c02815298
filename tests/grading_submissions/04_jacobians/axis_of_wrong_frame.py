# Uses the axis and origin of frame i instead of frame i-1.
# expect-fail: test_translation_jacobian_matches_reference test_translation_jacobian_finite_differences
def translation_jacobian(q):
    T = frames(q)
    p5 = T[-1][:3, 3]
    J = np.zeros((4, 5))
    for i in range(5):
        J[1:, i] = np.cross(T[i + 1][:3, 2], p5 - T[i + 1][:3, 3])
    return J
