"""The on-demand lectures' library support (issue 29): closed-form IK and the geometric Jacobian.

Each derivation is checked against an independent reference: DQ Robotics' forward kinematics
for the inverse kinematics, central differences of forward kinematics (through omega = 2 r_dot r*)
and DQ Robotics' pose Jacobian for the geometric Jacobian.
"""
import math

import numpy as np
import pytest

from conftest import reference_library
from umirobot_edu import UMIRobot
from umirobot_edu.maths import manipulability
from umirobot_edu.maths import quaternion as Q
from umirobot_edu.maths.dh import DHTable, SerialManipulator

ROBOTS = {"umirobot": UMIRobot, "paper": UMIRobot.paper}
HALF_PI = math.pi / 2


def dq_model(robot):
    dqr = reference_library("dqrobotics.robot_modeling")
    dh = robot.dh
    return dqr, dqr.DQ_SerialManipulatorDH(np.array([dh.theta, dh.d, dh.a, dh.alpha, [0.0] * 5]))


def random_q(n, seed, spread=HALF_PI):
    return np.random.default_rng(seed).uniform(-spread, spread, size=(n, 5))


# -- wrist_ik: every branch, against DQ Robotics' forward kinematics ----------------------------------------
@pytest.mark.parametrize("name", ROBOTS)
def test_every_wrist_branch_puts_the_wrist_at_the_target_by_an_outside_fk(name):
    robot = ROBOTS[name]()
    _, ref = dq_model(robot)
    for q in random_q(300, seed=1):
        p = robot.fkine(q).translation
        branches = robot.wrist_ik(p)
        assert branches.shape == (4, 3)
        for b in branches:
            x = ref.fkm(np.concatenate([b, np.random.default_rng(3).uniform(-1, 1, 2)]))  # q3, q4 anything
            assert np.allclose(x.translation().vec4()[1:], p, atol=1e-12, rtol=0)
        inside = robot.wrist_ik(p, within_limits=True)
        assert any(np.allclose(b, q[:3], atol=1e-9) for b in inside), "the configuration the target came from"
        assert all(np.all(np.abs(b) <= HALF_PI + 1e-12) for b in inside)


def test_four_branches_are_distinct_and_the_limits_leave_one_in_front():
    robot = UMIRobot()
    p = np.array([0.12, 0.04, 0.02])
    branches = robot.wrist_ik(p)
    assert len({tuple(np.round(b, 9)) for b in branches}) == 4
    assert robot.wrist_ik(p, within_limits=True).shape == (1, 3)


def test_reach_limits_give_an_empty_list_and_the_rim_one_elbow():
    robot = UMIRobot()
    d0, a1, d3 = robot.dh.d[0], robot.dh.a[1], robot.dh.d[3]
    for rho in (a1 + d3 + 1e-6, d3 - a1 - 1e-6, 0.5):
        out = robot.wrist_ik([rho, 0.0, d0])
        assert out.shape == (0, 3) and robot.wrist_ik([rho, 0.0, d0], within_limits=True).shape == (0, 3)
    stretched = robot.wrist_ik([a1 + d3, 0.0, d0])
    assert stretched.shape == (2, 3) and np.allclose(stretched[:, 2], HALF_PI)  # the two elbows meet
    assert np.allclose(robot.fkine(np.r_[stretched[0], 0, 0]).translation, [a1 + d3, 0, d0], atol=1e-12)


def test_a_target_on_the_base_axis_uses_q0_zero_and_its_turn():
    robot = UMIRobot()
    p = np.array([0.0, 0.0, robot.dh.d[0] + 0.2])
    branches = robot.wrist_ik(p)
    assert set(np.round(branches[:, 0], 12)) == {0.0, round(math.pi, 12)}
    for b in branches:
        assert np.allclose(robot.fkine(np.r_[b, 0, 0]).translation, p, atol=1e-12)


@pytest.mark.parametrize("bad", [[0.1, 0.2], [0.1, np.nan, 0.0], "0.1 0 0", [[0.1, 0, 0]]])
def test_wrist_ik_refuses_what_is_no_point(bad):
    with pytest.raises(ValueError, match="finite 3-vector"):
        UMIRobot().wrist_ik(bad)


def test_wrist_ik_refuses_a_table_of_another_shape():
    other = DHTable((0,) * 5, (0.1,) * 5, (0.1,) * 5, (0,) * 5, (-1,) * 5, (1,) * 5, name="other")
    with pytest.raises(ValueError, match="table shape"):
        UMIRobot(other).wrist_ik([0.1, 0.0, 0.1])


# -- approach_ik: position and approach direction -----------------------------------------------------------
@pytest.mark.parametrize("name", ROBOTS)
def test_approach_ik_reaches_position_and_approach_and_finds_the_original(name):
    robot = ROBOTS[name]()
    _, ref = dq_model(robot)
    for q in random_q(200, seed=5):
        pose = robot.fkine(q)
        a = Q.rotate(pose.rotation, robot.approach_in_flange)
        solutions = robot.approach_ik(pose.translation, 3.0 * a)  # any length
        assert len(solutions) == 8
        for s in solutions:
            x = ref.fkm(s)
            assert np.allclose(x.translation().vec4()[1:], pose.translation, atol=1e-12, rtol=0)
            assert np.allclose(Q.rotate(x.rotation().vec4(), robot.approach_in_flange), a, atol=1e-9, rtol=0)
        inside = robot.approach_ik(pose.translation, a, within_limits=True)
        assert any(np.allclose(s, q, atol=1e-8) for s in inside)


def test_the_approach_is_the_grasp_points_direction_and_the_paper_tools_z():
    from umirobot_edu.maths.description import GRASP_POINT_IN_FLANGE_M

    grasp = np.array(GRASP_POINT_IN_FLANGE_M)
    assert np.allclose(UMIRobot().approach_in_flange, grasp / np.linalg.norm(grasp))
    # the paper's alpha5 = pi/2 makes the flange's z the approach: the same world direction for every q
    for q in random_q(50, seed=6):
        a_code = Q.rotate(UMIRobot().fkine(q).rotation, [0, -1, 0])
        a_paper = Q.rotate(UMIRobot.paper().fkine(q).rotation, [0, 0, 1])
        assert np.allclose(a_code, a_paper, atol=1e-12)


def test_approach_ik_gripper_down_and_unreachable_cases():
    robot = UMIRobot()
    (q,) = robot.approach_ik([0.15, 0.0, 0.1], [0, 0, -1], within_limits=True)
    assert np.allclose(Q.rotate(robot.fkine(q).rotation, robot.approach_in_flange), [0, 0, -1], atol=1e-12)
    # pointing back along the forearm needs |q4| = pi: no solution inside the limits
    arm = robot.wrist_ik([0.15, 0.0, 0.1], within_limits=True)[0]
    f = robot.frames(np.r_[arm, 0, 0])[3][:3, 2]
    assert robot.approach_ik([0.15, 0.0, 0.1], -f, within_limits=True).shape == (0, 5)
    assert robot.approach_ik([0.0, 0.0, 1.0], [0, 0, -1]).shape == (0, 5)
    with pytest.raises(ValueError, match="non-zero"):
        robot.approach_ik([0.15, 0.0, 0.1], [0, 0, 0])


# -- the geometric Jacobian and omega ------------------------------------------------------------------------
def test_angular_velocity_of_a_known_motion():
    a, b = 0.7, -1.3  # r(t) = rz(a t) rx(b t): omega = a z + b Rz(a t) x
    for t in (0.0, 0.4, 2.5):
        def r(s):
            return Q.hamilton_product(Q.from_axis_angle([0, 0, 1], a * s), Q.from_axis_angle([1, 0, 0], b * s))
        h = 1e-6
        omega = Q.angular_velocity(r(t), (r(t + h) - r(t - h)) / (2 * h))
        assert np.allclose(omega, [b * math.cos(a * t), b * math.sin(a * t), a], atol=1e-8)
        assert np.allclose(Q.angular_velocity(-r(t), -(r(t + h) - r(t - h)) / (2 * h)), omega)  # r and -r


@pytest.mark.parametrize("name", ROBOTS)
def test_geometric_jacobian_against_central_differences_of_fk(name):
    robot = ROBOTS[name]()
    eps = 1e-6
    for q in random_q(40, seed=7, spread=math.pi):
        J = robot.geometric_jacobian(q)
        r = robot.fkine(q).rotation
        for j, e in enumerate(np.eye(5)):
            plus, minus = robot.fkine(q + eps * e), robot.fkine(q - eps * e)
            v = (plus.translation - minus.translation) / (2 * eps)
            omega = Q.angular_velocity(r, (plus.rotation - minus.rotation) / (2 * eps))
            assert np.allclose(J[:, j], np.r_[v, omega], atol=1e-8), (q, j)


@pytest.mark.parametrize("name", ROBOTS)
def test_geometric_jacobian_from_vec4_equals_the_column_formula_and_dq_robotics(name):
    robot = ROBOTS[name]()
    dqr, ref = dq_model(robot)
    general = SerialManipulator(robot.dh)
    for q in random_q(100, seed=8, spread=math.pi):
        J = robot.geometric_jacobian(q)
        assert J.shape == (6, 5)
        assert np.allclose(J, general.geometric_jacobian(q), atol=1e-12)  # [z_i x (t - p_i); z_i]
        x = ref.fkm(q)
        Jdq = ref.pose_jacobian(q)
        assert np.allclose(J[:3], dqr.DQ_Kinematics.translation_jacobian(Jdq, x)[1:], atol=1e-10)
        r = x.rotation().vec4()
        Jw = 2 * Q.hamilton_minus(Q.conjugate(r)) @ dqr.DQ_Kinematics.rotation_jacobian(Jdq)
        assert np.allclose(J[3:], Jw[1:], atol=1e-10)


def test_manipulability_vanishes_at_the_stretched_elbow_only_with_the_wrist_aligned():
    robot = UMIRobot()
    J = robot.geometric_jacobian([0.0, 0.3, 1.2, 0.2, 0.4])
    assert math.isclose(manipulability(J), math.sqrt(np.linalg.det(J.T @ J)), rel_tol=1e-9)
    assert math.isclose(manipulability(J[:3]), math.sqrt(np.linalg.det(J[:3] @ J[:3].T)), rel_tol=1e-9)
    assert manipulability(robot.geometric_jacobian([0.0, 0.3, HALF_PI, 0.0, 0.4])) == 0.0
    assert manipulability(robot.geometric_jacobian([0.0, 0.3, HALF_PI, 0.3, 0.4])) > 1e-4
    assert manipulability(robot.geometric_jacobian([0.0, 0.3, HALF_PI, 0.3, 0.4])[:3]) == 0.0
    with pytest.raises(ValueError):
        manipulability([1.0, 2.0])
