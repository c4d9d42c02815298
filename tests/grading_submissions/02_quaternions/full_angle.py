# Forgets the half angle: cos(theta), sin(theta) n. Still composes, so only the value test fails.
# expect-fail: test_axis_angle
def axis_angle_to_quaternion(axis, angle):
    n = np.asarray(axis, dtype=float)
    length = np.linalg.norm(n)
    if length < 1e-12:
        raise ValueError("zero axis")
    return np.concatenate([[np.cos(angle)], np.sin(angle) * n / length])
