# Multiplies the axis on the wrong side: 1/2 r (0, z) instead of 1/2 (0, z) r.
# expect-fail: test_rotation_jacobian_matches_reference test_rotation_jacobian_finite_differences
def rotation_jacobian(q):
    T = frames(q)
    r = pose_quaternion(q)
    J = np.zeros((4, 5))
    for i in range(5):
        J[:, i] = 0.5 * hamilton_product(r, np.concatenate([[0.0], T[i][:3, 2]]))
    return J
