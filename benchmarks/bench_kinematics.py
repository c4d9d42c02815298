"""Kinematics speed, side by side with DQ Robotics and pinocchio (both C++) in the same run.

Run by hand (not a timed test)::

    .venv/bin/python benchmarks/bench_kinematics.py [--calls 20000]

(if OPENBLAS_CORETYPE or OPENBLAS_L2_SIZE are set, unset both for the run:
``env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE .venv/bin/python ...``).

Ours and the references are interleaved call by call, in a shuffled order, with a
fresh random configuration every call, so load on the machine hits all of them
alike. Each call is timed on its own; the table gives the minimum and the
median per call, and the ratios ours / reference of both (< 1: ours is faster;
the target, issue 31: FK + J_t + J_r <= 1.0 x DQ Robotics' own calls).

- DQ Robotics: ``DQ_SerialManipulatorDH`` built from the same DH table; ``fkm`` and
  ``pose_jacobian`` plus its translation and rotation Jacobians (what our call returns).
- pinocchio: the model of ``robot.to_urdf()``; FK of the flange frame, and the frame's
  6 x 5 geometric Jacobian (the same information as our two 4 x 5 ones).
"""
from __future__ import annotations

import argparse
import random
import statistics
import time

import numpy as np

from umirobot_edu import UMIRobot


def interleaved(calls: dict, qs: np.ndarray, seed: int = 0) -> dict[str, list[float]]:
    """Seconds per call of each function, called in a shuffled order on each q in turn."""
    names = list(calls)
    times = {name: [] for name in names}
    order = random.Random(seed)
    clock = time.perf_counter
    for q in qs:
        order.shuffle(names)
        for name in names:
            fn = calls[name]
            t0 = clock()
            fn(q)
            times[name].append(clock() - t0)
    overhead = min(_empty_call_times(qs[:2000]))  # the timer and the call itself
    return {name: [t - overhead for t in ts] for name, ts in times.items()}


def _empty_call_times(qs) -> list[float]:
    def nothing(q):
        return q

    clock = time.perf_counter
    out = []
    for q in qs:
        t0 = clock()
        nothing(q)
        out.append(clock() - t0)
    return out


def references(robot):
    """The DQ Robotics and pinocchio models of ``robot`` (None for a missing library)."""
    dq = pin = None
    try:
        from dqrobotics.robot_modeling import DQ_Kinematics, DQ_SerialManipulatorDH

        dh = robot.dh
        dq = (DQ_SerialManipulatorDH(np.array([dh.theta, dh.d, dh.a, dh.alpha, [0.0] * robot.n])), DQ_Kinematics)
    except ImportError:
        print("dqrobotics is not installed (pip install -e .[test]): its rows are skipped")
    try:
        import pinocchio

        model = pinocchio.buildModelFromXML(robot.to_urdf())
        pin = (pinocchio, model, model.createData(), model.getFrameId("flange"))
    except ImportError:
        print("pinocchio is not installed (pip install pin): its rows are skipped")
    return dq, pin


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000, help="configurations (calls of each function)")
    parser.add_argument("--batch", type=int, default=10**6, help="configurations in the batched FK")
    args = parser.parse_args(argv)

    robot = UMIRobot()
    dq, pin = references(robot)
    rng = np.random.default_rng(0)
    qs = rng.uniform(-1.5, 1.5, size=(args.calls, 5))

    fk = {"ours": robot.fkine}
    full = {"ours": robot.fkine_and_jacobians}
    if dq:
        ref, K = dq

        def dq_fk(q):
            x = ref.fkm(q)
            return x.translation().vec4(), x.rotation().vec4()

        def dq_full(q):
            x = ref.fkm(q)
            J = ref.pose_jacobian(q)
            return x, K.translation_jacobian(J, x), K.rotation_jacobian(J)

        fk["DQ Robotics"], full["DQ Robotics"] = dq_fk, dq_full
    if pin:
        p, model, data, flange = pin
        world = p.LOCAL_WORLD_ALIGNED

        def pin_fk(q):
            p.forwardKinematics(model, data, q)
            return p.updateFramePlacement(model, data, flange)

        def pin_full(q):
            p.computeJointJacobians(model, data, q)  # runs the forward kinematics too
            pose = p.updateFramePlacement(model, data, flange)
            return pose, p.getFrameJacobian(model, data, flange, world)

        fk["pinocchio"], full["pinocchio"] = pin_fk, pin_full

    print(f"{args.calls} calls each, interleaved, a fresh q per call; times per call in microseconds\n")
    header = f"{'operation':<18}{'library':<13}{'min':>8}{'median':>9}{'ours/ref min':>14}{'ours/ref median':>17}"
    print(header)
    print("-" * len(header))
    for label, calls in (("FK (t, r)", fk), ("FK + J_t + J_r", full)):
        times = interleaved(calls, qs)
        ours_min, ours_med = min(times["ours"]), statistics.median(times["ours"])
        for name, ts in times.items():
            lo, med = min(ts), statistics.median(ts)
            ratios = "" if name == "ours" else f"{ours_min / lo:>14.2f}{ours_med / med:>17.2f}"
            print(f"{label:<18}{name:<13}{lo * 1e6:>8.2f}{med * 1e6:>9.2f}{ratios}")
            label = ""

    # Not like for like: ours is one vectorised numpy call over the whole batch, the
    # references have no batched FK and are called once per configuration from Python.
    Q = rng.uniform(-1.5, 1.5, size=(args.batch, 5))
    best = min(_timed(robot.fkine, Q) for _ in range(3))
    print(f"\nbatched FK of {args.batch} configurations (ours vectorised over the batch;")
    print("the references have no batched call: one Python-level call per configuration):")
    print(f"  ours, one call           {args.batch / best / 1e6:8.2f} M configurations/s")
    for name in ("DQ Robotics", "pinocchio"):
        if name in fk:
            per_call = statistics.median(interleaved({name: fk[name]}, qs[:5000])[name])
            print(f"  {name + ', a Python loop':<25}{1 / per_call / 1e6:8.3f} M configurations/s")


def _timed(fn, arg) -> float:
    t0 = time.perf_counter()
    fn(arg)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
