# The modified (Craig) convention Rx(alpha) Tx(a) Rz(theta) Tz(d) instead of the standard one.
# expect-fail: test_dh_transform_is_the_product test_dh_transform_matches_reference test_fkine_home test_fkine_random_configurations test_pose
def dh_transform(theta, d, a, alpha):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ])
