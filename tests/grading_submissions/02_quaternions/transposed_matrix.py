# Returns R transposed (the inverse rotation).
# expect-fail: test_rotation_matrix test_rotation_matrix_of_product
_right = quaternion_to_rotation_matrix


def quaternion_to_rotation_matrix(r):
    return _right(r).T
