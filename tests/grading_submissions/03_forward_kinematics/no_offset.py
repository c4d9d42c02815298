# Forgets the joint-angle offset theta0 = -pi/2 of joint q1 (row 1 of the DH table; the paper's joint 2).
# expect-fail: test_fkine_home test_fkine_random_configurations test_pose
def umirobot_fkine(q):
    q = np.asarray(q, dtype=float)
    if q.shape != (5,):
        raise ValueError("q must have shape (5,)")
    T = np.eye(4)
    for i in range(5):
        T = T @ dh_transform(q[i], UMIROBOT_DH["d"][i], UMIROBOT_DH["a"][i], UMIROBOT_DH["alpha"][i])
    return T
