# Always uses e- = r* rd - 1: wrong for half of all rotation pairs; near the goal (where
# r* rd ~ +1 for these test goals) the controller still works, so only the error tests fail.
# expect-fail: test_switching_error_matches_reference test_switching_error_picks_the_smaller
def switching_rotation_error(r, rd):
    return hamilton_product(conjugate(np.asarray(r, float)), np.asarray(rd, float)) - np.array([1.0, 0, 0, 0])
