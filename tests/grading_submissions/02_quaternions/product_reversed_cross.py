# Cross product in the wrong order: computes b a instead of a b. The product is still
# associative and norm-preserving, so those property tests pass; rotations come out inverted.
# expect-fail: test_product_of_units test_product_matches_reference test_rotate_vector test_rotation_matrix test_rotation_matrix_of_product
def hamilton_product(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    w = a[0] * b[0] - a[1:] @ b[1:]
    v = a[0] * b[1:] + b[0] * a[1:] + np.cross(b[1:], a[1:])
    return np.concatenate([[w], v])
