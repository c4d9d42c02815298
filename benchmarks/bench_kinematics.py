"""Kinematics speed, side by side with DQ Robotics (C++) in the same run.

Run by hand:  .venv/bin/python benchmarks/bench_kinematics.py

Prints microseconds per call and the ratio ours / DQ Robotics (< 1 is faster).
"""
from __future__ import annotations

import math
import time

import numpy as np

from umirobot_edu import UMIRobot


def per_call(fn, args_list, repeat: int = 5) -> float:
    """Best-of-``repeat`` mean seconds per call over ``args_list``."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for a in args_list:
            fn(a)
        best = min(best, (time.perf_counter() - t0) / len(args_list))
    return best


def main() -> None:
    from dqrobotics.robot_modeling import DQ_Kinematics, DQ_SerialManipulatorDH

    robot = UMIRobot()
    dh = robot.dh
    ref = DQ_SerialManipulatorDH(np.array([dh.theta, dh.d, dh.a, dh.alpha, [0.0] * 5]))
    rng = np.random.default_rng(0)
    qs = list(rng.uniform(-1.5, 1.5, size=(20000, 5)))  # a new q every call: no cache hits

    def ours_fk(q):
        return robot.fkine(q)

    def ours_all(q):
        return robot.fkine_and_jacobians(q)

    def dq_fk(q):
        x = ref.fkm(q)
        return x.translation().vec4(), x.rotation().vec4()

    def dq_all(q):
        x = ref.fkm(q)
        J = ref.pose_jacobian(q)
        return x, DQ_Kinematics.translation_jacobian(J, x), DQ_Kinematics.rotation_jacobian(J)

    rows = []
    for name, ours, theirs in [("one FK (t, r)", ours_fk, dq_fk), ("FK + J_t + J_r", ours_all, dq_all)]:
        a, b = per_call(ours, qs), per_call(theirs, qs)
        rows.append((name, a * 1e6, b * 1e6, a / b))

    n = 10**6
    Q = rng.uniform(-1.5, 1.5, size=(n, 5))
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        robot.fkine(Q)
        best = min(best, time.perf_counter() - t0)
    sub = list(Q[:20000])
    dq_each = per_call(dq_fk, sub, repeat=2)
    batch_rate = n / best
    dq_rate = 1 / dq_each

    print(f"{'operation':<22}{'ours [us]':>12}{'DQ Robotics [us]':>18}{'ratio':>8}")
    for name, a, b, ratio in rows:
        print(f"{name:<22}{a:>12.2f}{b:>18.2f}{ratio:>8.2f}")
    print(
        f"{'batch FK 10^6':<22}{batch_rate / 1e6:>10.2f} M/s{dq_rate / 1e6:>16.3f} M/s"
        f"{batch_rate / dq_rate:>8.1f}x  (target >= 2 M/s; DQ Robotics one call at a time)"
    )


if __name__ == "__main__":
    main()
