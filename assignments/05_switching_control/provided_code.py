# Provided code of assignments 05 and 06 (both manifests list this file): `umirobot-edu assign` appends it
# to provided_05.py / provided_06.py, after the library functions the manifest lists (hamilton_product,
# conjugate, ...), which it uses. 04's solution, as plain code: 04 is due before 05 opens.
import numpy as np


UMIROBOT_DH = {
    "theta": np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0]),
    "d": np.array([0.0245, 0.0, 0.0, 0.16519, 0.0]),
    "a": np.array([0.0, 0.0813, 0.0, 0.0, 0.0]),
    "alpha": np.array([-np.pi / 2, np.pi, np.pi / 2, -np.pi / 2, 0.0]),
}


Q_MIN, Q_MAX = -np.pi / 2 * np.ones(5), np.pi / 2 * np.ones(5)


def pose_and_jacobians(q):
    """(t (3,), r (4,), Jt (4, 5), Jr (4, 5)) of the flange for joint angles q (5,)."""
    q = np.asarray(q, dtype=float)
    T, r, frames = np.eye(4), np.array([1.0, 0.0, 0.0, 0.0]), [np.eye(4)]
    for i in range(5):
        th, al = UMIROBOT_DH["theta"][i] + q[i], UMIROBOT_DH["alpha"][i]
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        T = T @ np.array([[ct, -st * ca, st * sa, UMIROBOT_DH["a"][i] * ct],
                          [st, ct * ca, -ct * sa, UMIROBOT_DH["a"][i] * st],
                          [0.0, sa, ca, UMIROBOT_DH["d"][i]], [0.0, 0.0, 0.0, 1.0]])
        frames.append(T)
        r = hamilton_product(hamilton_product(r, np.array([np.cos(th / 2), 0, 0, np.sin(th / 2)])),
                             np.array([np.cos(al / 2), np.sin(al / 2), 0, 0]))
    t = T[:3, 3].copy()
    Jt, Jr = np.zeros((4, 5)), np.zeros((4, 5))
    for i in range(5):
        z, p = frames[i][:3, 2], frames[i][:3, 3]
        Jt[1:, i] = np.cross(z, t - p)
        Jr[:, i] = 0.5 * hamilton_product(np.concatenate([[0.0], z]), r)
    return t, r, Jt, Jr
