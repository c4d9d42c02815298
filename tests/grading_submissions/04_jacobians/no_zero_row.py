# Returns the 3x5 Jacobian of t instead of the 4x5 Jacobian of vec4(t).
# expect-fail: test_translation_jacobian_matches_reference test_translation_jacobian_finite_differences
_full = translation_jacobian


def translation_jacobian(q):
    return _full(q)[1:]
