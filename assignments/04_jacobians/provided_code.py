# Assignment 04's own provided code: `umirobot-edu assign` appends it to provided_04.py,
# after the library functions the manifest lists (dh_transform, hamilton_product), which it uses.
import numpy as np


UMIROBOT_DH = {
    "theta": np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0]),
    "d": np.array([0.0245, 0.0, 0.0, 0.16519, 0.0]),
    "a": np.array([0.0, 0.0813, 0.0, 0.0, 0.0]),
    "alpha": np.array([-np.pi / 2, np.pi, np.pi / 2, -np.pi / 2, 0.0]),
}


def frames(q):
    """The transforms 0T0 (identity), 0T1, ..., 0T5 for joint angles q = (q0, ..., q4)."""
    q = np.asarray(q, dtype=float)
    out = [np.eye(4)]
    for i in range(5):
        out.append(out[-1] @ dh_transform(UMIROBOT_DH["theta"][i] + q[i], UMIROBOT_DH["d"][i],
                                          UMIROBOT_DH["a"][i], UMIROBOT_DH["alpha"][i]))
    return out
