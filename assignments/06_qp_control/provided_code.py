# Assignment 06's own provided code, appended to provided_06.py after 05's provided code (the UMIRobot's
# pose and Jacobians) and the library functions the manifest lists (hamilton_product, conjugate,
# hamilton_minus). 05's solution, as plain code: 05 is due before 06 opens.
import numpy as np


def task_errors_and_jacobians(q, td, rd):
    """(e_t, e_r, Jt, Je) for the controller (assignment 05)."""
    t, r, Jt, Jr = pose_and_jacobians(q)
    x = hamilton_product(conjugate(r), np.asarray(rd, dtype=float))
    one = np.array([1.0, 0.0, 0.0, 0.0])
    e_r = x - one if np.linalg.norm(x - one) < np.linalg.norm(x + one) else x + one
    e_t = np.concatenate([[0.0], t - np.asarray(td, dtype=float)])
    Je = hamilton_minus(rd) @ np.diag([1.0, -1.0, -1.0, -1.0]) @ Jr
    return e_t, e_r, Jt, Je
