"""The instructor solutions (the graders' references) agree with independent references:
the umirobot_edu library and DQ Robotics. Each solution runs in its grading sandbox,
exactly as when it grades, and is called through the same proxy."""
from __future__ import annotations


import numpy as np
import pytest

from conftest import reference_library
from grading_submissions.cases import ASSIGNMENTS

from umirobot_edu import UMIRobot
from umirobot_edu.instructor.grading.runner import Assignment, Reference

RNG_SEED = 20260
Q = np.random.default_rng(RNG_SEED).uniform(-np.pi / 2, np.pi / 2, size=(6, 5))


@pytest.fixture(scope="module")
def refs():
    opened = {}

    def get(name):
        if name not in opened:
            opened[name] = Reference(Assignment.load(ASSIGNMENTS / name)).proxy()
        return opened[name]

    yield get
    for proxy in opened.values():
        proxy._sandbox.close()


def _same_up_to_sign(a, b, atol=1e-10):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.allclose(a, b, atol=atol) or np.allclose(a, -b, atol=atol)


def _dq_robot():
    DQ_SerialManipulatorDH = reference_library("dqrobotics.robot_modeling").DQ_SerialManipulatorDH
    table = UMIRobot().dh.as_array()  # (5 joints, [theta, d, a, alpha])
    return DQ_SerialManipulatorDH(np.vstack([table.T, np.zeros(5)]))  # last row: all revolute


def test_fk_solution_agrees_with_library_and_dqrobotics(refs):
    from dqrobotics import vec3, vec4

    ref, robot, dq = refs("03_forward_kinematics"), UMIRobot(), _dq_robot()
    for q in Q:
        T = ref.umirobot_fkine(q)
        pose = robot.fkine(q)
        assert np.allclose(T, pose.as_matrix(), atol=1e-12)
        t, r = ref.umirobot_pose(q)
        x = dq.fkm(q)
        assert np.allclose(t, vec3(x.translation()), atol=1e-12)
        assert _same_up_to_sign(r, vec4(x.P())) and _same_up_to_sign(r, np.asarray(pose.rotation))


def test_jacobian_solutions_agree_with_library_and_dqrobotics(refs):
    from dqrobotics import vec4
    from dqrobotics.robot_modeling import DQ_Kinematics

    ref, robot, dq = refs("04_jacobians"), UMIRobot(), _dq_robot()
    for q in Q:
        r = ref.pose_quaternion(q)
        x = dq.fkm(q)
        sign = 1.0 if np.allclose(r, vec4(x.P()), atol=1e-10) else -1.0
        assert np.allclose(r, sign * vec4(x.P()), atol=1e-10)
        J = dq.pose_jacobian(q)
        assert np.allclose(ref.translation_jacobian(q), DQ_Kinematics.translation_jacobian(J, x), atol=1e-10)
        assert np.allclose(ref.rotation_jacobian(q), sign * DQ_Kinematics.rotation_jacobian(J), atol=1e-10)
        assert np.allclose(ref.translation_jacobian(q), robot.translation_jacobian(q), atol=1e-10)


def test_switching_error_and_pinv_solution_agree_with_library(refs):
    from umirobot_edu.control import switching_error_jacobian, switching_rotation_error

    ref, robot = refs("05_switching_control"), UMIRobot()
    rng = np.random.default_rng(RNG_SEED + 1)
    for q in Q:
        r, rd = rng.normal(size=(2, 4))
        r, rd = r / np.linalg.norm(r), rd / np.linalg.norm(rd)
        assert np.allclose(ref.switching_rotation_error(r, rd), switching_rotation_error(r, rd), atol=1e-12)
        Jr = robot.rotation_jacobian(q)
        assert np.allclose(ref.rotation_error_jacobian(Jr, rd), switching_error_jacobian(rd, Jr), atol=1e-12)


def test_qp_solution_reaches_the_library_controllers_cost(refs):
    from umirobot_edu.control import QPController

    ref, robot = refs("06_qp_control"), UMIRobot()
    # the assignment's rows are -u <= q - q_min, u <= q_max - q: the library's with limit gain 1
    ctrl = QPController(robot, alpha=0.999, damping=0.01, gain=4.0, sampling_time=0.008, limit_gain=1.0)
    rng = np.random.default_rng(RNG_SEED + 2)
    for q in Q * 0.9:
        pose = robot.fkine(rng.uniform(-1.2, 1.2, size=5))
        td, rd = np.asarray(pose.translation), np.asarray(pose.rotation)
        u_solution, u_library = ref.qp_control(q, td, rd), ctrl.step(q, td, rd)
        mine, theirs = ctrl.cost(q, td, rd, u_solution), ctrl.cost(q, td, rd, u_library)
        assert abs(mine - theirs) <= 1e-6 * max(1.0, theirs), (q, mine, theirs)
