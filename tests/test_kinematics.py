"""UMIRobot kinematics against DQ Robotics, central differences and sympy."""
import math

import numpy as np
import pytest
import sympy as sp

from umirobot_edu import UMIRobot
from umirobot_edu.maths import quaternion as Q
from umirobot_edu.maths.dh import DHTable, SerialManipulator, dh_transform
from umirobot_edu.maths.umirobot import UMIROBOT_DH

import dqrobotics.robot_modeling as dqr  # the outside reference (test extra: pip install -e .[test])

ROBOTS = {"umirobot": UMIRobot, "paper": UMIRobot.paper}


def dq_model(robot):
    dh = robot.dh
    table = np.array([dh.theta, dh.d, dh.a, dh.alpha, [0.0] * 5])  # 0 = revolute
    return dqr.DQ_SerialManipulatorDH(table)


def random_q(n, seed, spread=math.pi):
    return np.random.default_rng(seed).uniform(-spread, spread, size=(n, 5))


@pytest.mark.parametrize("name", ROBOTS)
def test_fk_and_jacobians_match_dq_robotics(name):
    robot = ROBOTS[name]()
    ref = dq_model(robot)
    for q in random_q(200, seed=1):
        pose, Jt, Jr = robot.fkine_and_jacobians(q)
        x = ref.fkm(q)
        J = ref.pose_jacobian(q)
        assert np.allclose(pose.translation, x.translation().vec4()[1:], atol=1e-12, rtol=0)
        assert np.allclose(pose.rotation, x.rotation().vec4(), atol=1e-12, rtol=0)
        assert np.allclose(Jt, dqr.DQ_Kinematics.translation_jacobian(J, x), atol=1e-10, rtol=0)
        assert np.allclose(Jr, dqr.DQ_Kinematics.rotation_jacobian(J), atol=1e-10, rtol=0)


@pytest.mark.parametrize("name", ROBOTS)
def test_generated_code_matches_general_path(name):
    robot = ROBOTS[name]()
    general = SerialManipulator(robot.dh)
    for q in random_q(50, seed=2):
        a = robot.fkine_and_jacobians(q)
        b = general.fkine_and_jacobians(q)
        assert np.allclose(a[0].translation, b[0].translation, atol=1e-13)
        assert np.allclose(a[0].rotation, b[0].rotation, atol=1e-13)
        assert np.allclose(a[1], b[1], atol=1e-12) and np.allclose(a[2], b[2], atol=1e-12)
        assert np.allclose(general.frames(q)[-1], a[0].as_matrix(), atol=1e-12)


def test_jacobians_match_central_differences():
    robot = UMIRobot()
    eps = 1e-6
    for q in random_q(30, seed=4):
        Jt, Jr = robot.translation_jacobian(q), robot.rotation_jacobian(q)
        for j in range(5):
            dq = np.zeros(5)
            dq[j] = eps
            plus, minus = robot.fkine(q + dq), robot.fkine(q - dq)
            dt = (plus.translation - minus.translation) / (2 * eps)
            dr = (plus.rotation - minus.rotation) / (2 * eps)
            assert np.allclose(Jt[1:, j], dt, atol=1e-8)
            assert Jt[0, j] == 0.0
            assert np.allclose(Jr[:, j], dr, atol=1e-8)


def test_home_pose_is_the_documented_one():
    pose = UMIRobot().fkine(np.zeros(5))
    assert np.allclose(pose.translation, [0.16519, 0.0, 0.1058], atol=1e-12)
    assert math.isclose(Q.norm(pose.rotation), 1.0)
    # the paper's variant moves the base by the dropped zero
    paper = UMIRobot.paper().fkine(np.zeros(5))
    assert np.allclose(paper.translation, [0.16519, 0.0, 0.1058 - 0.0245 + 0.00245], atol=1e-12)


def test_batch_equals_one_by_one_and_is_vectorised_shape():
    robot = UMIRobot()
    Qs = random_q(500, seed=5)
    batch = robot.fkine(Qs)
    assert batch.translation.shape == (500, 3)
    assert batch.rotation.shape == (500, 4)
    assert batch.as_matrix().shape == (500, 4, 4)
    assert len(batch) == 500
    for i in (0, 17, 499):
        one = robot.fkine(Qs[i])
        assert np.allclose(batch.translation[i], one.translation, atol=1e-14)
        assert np.allclose(batch.rotation[i], one.rotation, atol=1e-14)
        assert np.allclose(batch.as_matrix()[i], one.as_matrix(), atol=1e-14)
    # a custom table goes through the general path, batched as well
    custom = SerialManipulator(UMIROBOT_DH)
    assert np.allclose(custom.fkine(Qs).translation, batch.translation, atol=1e-13)


def test_as_matrix_is_product_of_dh_transforms():
    robot = UMIRobot()
    q = np.array([0.3, -0.2, 0.5, 1.0, -0.7])
    T = np.eye(4)
    for i in range(5):
        T = T @ dh_transform(robot.dh.theta[i] + q[i], robot.dh.d[i], robot.dh.a[i], robot.dh.alpha[i])
    assert np.allclose(robot.fkine(q).as_matrix(), T, atol=1e-14)
    assert np.allclose(robot.frames(q)[-1], T)
    assert robot.frames(q).shape == (6, 4, 4)


def test_symbolic_equals_numeric():
    from umirobot_edu.maths.symbolic import joint_symbols, symbolic_fkine, symbolic_jacobians, symbolic_pose

    robot = UMIRobot()
    q = joint_symbols()
    _, T = symbolic_fkine(robot.dh, q)
    t, r = symbolic_pose(robot.dh, q)
    Jt, Jr = symbolic_jacobians(robot.dh, q)
    f = sp.lambdify(q, [T, sp.Matrix(t), sp.Matrix(r), Jt, Jr], "numpy")
    for qv in random_q(10, seed=6):
        Tn, tn, rn, Jtn, Jrn = (np.array(v, dtype=float) for v in f(*qv))
        pose, Jt_num, Jr_num = robot.fkine_and_jacobians(qv)
        assert np.allclose(Tn, pose.as_matrix(), atol=1e-12)
        assert np.allclose(tn.ravel(), pose.translation, atol=1e-12)
        assert np.allclose(rn.ravel(), pose.rotation, atol=1e-12)
        assert np.allclose(Jtn, Jt_num, atol=1e-12) and np.allclose(Jrn, Jr_num, atol=1e-12)


def test_committed_generated_code_is_up_to_date():
    from umirobot_edu.maths import codegen as kinematics_codegen

    assert kinematics_codegen.GENERATED_PATH.read_text() == kinematics_codegen.generate_source(), (
        "regenerate with: python -m umirobot_edu.maths.codegen"
    )


def test_returned_arrays_are_independent():
    robot = UMIRobot()
    q = np.full(5, 0.2)
    pose = robot.fkine(q)
    pose.translation[:] = 99.0
    assert not np.allclose(robot.fkine(q).translation, 99.0)
    Jt = robot.translation_jacobian(q)
    Jt[:] = 0
    assert np.any(robot.translation_jacobian(q) != 0)


def test_limits_and_within_limits():
    robot = UMIRobot()
    assert np.allclose(robot.q_min, -np.pi / 2) and np.allclose(robot.q_max, np.pi / 2)
    assert robot.within_limits(np.zeros(5))
    assert not robot.within_limits([0, 0, 2.0, 0, 0])
    assert robot.within_limits(np.array([[0] * 5, [0, 0, 2, 0, 0]])).tolist() == [True, False]
    # kinematics outside the limits is still maths
    assert robot.fkine([0, 0, 2.0, 0, 0]).translation.shape == (3,)


@pytest.mark.parametrize(
    "bad, message",
    [
        ([0, 0, 0], r"shape \(5,\)"),
        (np.zeros((2, 4)), r"shape \(5,\)"),
        ([0, 0, float("nan"), 0, 0], "NaN or inf"),
        ([0, 0, 0, float("inf"), 0], "NaN or inf"),
        (np.array([[0, 0, 0, 0, np.nan]]), "NaN or inf"),
        ("abcde", "joint angles"),
    ],
)
def test_bad_q_raises_value_error(bad, message):
    robot = UMIRobot()
    for call in (robot.fkine, robot.translation_jacobian, robot.rotation_jacobian, robot.within_limits):
        if call is not robot.fkine and np.ndim(bad) == 2:
            continue
        with pytest.raises(ValueError, match=message):
            call(bad)


def test_bad_dh_table():
    with pytest.raises(ValueError, match="column 'd'"):
        DHTable(theta=(0, 0), d=(0,), a=(0, 0), alpha=(0, 0), q_min=(-1, -1), q_max=(1, 1))
    with pytest.raises(ValueError, match="q_min < q_max"):
        DHTable(theta=(0,), d=(0,), a=(0,), alpha=(0,), q_min=(1,), q_max=(-1,))


# -- the robot description (umirobot_edu.maths.description) -----------------------------------
def test_both_tables_use_the_one_joint_limit():
    from umirobot_edu.maths import description as D

    assert D.JOINT_LIMIT_RAD == math.pi / 2 == D.GRIPPER_LIMIT_RAD  # docs/robot-facts.md: +/- 90 degrees
    for robot in (UMIRobot(), UMIRobot.paper()):
        assert robot.q_min.tolist() == [-D.JOINT_LIMIT_RAD] * 5 == list(D.Q_MIN_RAD)
        assert robot.q_max.tolist() == [D.JOINT_LIMIT_RAD] * 5 == list(D.Q_MAX_RAD)
        assert robot.n == D.N_JOINTS == len(D.JOINT_SERVOS)


def test_description_geometry():
    from umirobot_edu.maths import description as D

    # the table is under the base servo (an MG996R, 42.9 mm) and the 6 mm base plate
    assert D.TABLE_TOP_Z_M == pytest.approx(-0.0489, abs=1e-12)
    assert D.TABLE_TOP_Z_M == -(D.JOINT_SERVOS[0].height_m + D.BASE_PLATE_HEIGHT_M)
    assert D.GRASP_OFFSET_M == pytest.approx(D.PALM_TO_FINGERS_M + D.FINGER_SIZE_M[0] / 2, abs=1e-15)
    assert [s.name for s in D.JOINT_SERVOS] == ["MG996R"] * 4 + ["SG90"] and D.GRIPPER_SERVO.name == "SG90"
    for servo in (D.MG996R, D.SG90):
        assert 0 < servo.shaft_from_end_m < servo.length_m < servo.tab_length_m
        assert 0 < servo.boss_radius_m < servo.horn_radius_m and servo.stall_torque_nm > 0


def test_grasp_point_at_home_is_ahead_of_the_flange():
    # lecture 13's grasp point: GRASP m from the flange along the flange's -y axis
    from umirobot_edu.maths.description import GRASP_OFFSET_M, GRASP_POINT_IN_FLANGE_M

    T = UMIRobot().fkine(np.zeros(5)).as_matrix()
    grasp = T[:3, 3] + T[:3, :3] @ np.array(GRASP_POINT_IN_FLANGE_M)
    assert np.allclose(grasp, T[:3, 3] - GRASP_OFFSET_M * T[:3, 1], atol=1e-15)
    assert np.allclose(grasp, [0.16519 + 0.0585, 0.0, 0.1058], atol=1e-12)  # straight ahead at home


def test_generated_layout_is_named_not_magic():
    from umirobot_edu.maths import _generated as gen
    from umirobot_edu.maths.codegen import output_layout

    assert {k: getattr(gen, k) for k in output_layout(5)} == output_layout(5)
    q = (0.1, -0.2, 0.3, -0.4, 0.5)
    values = gen.umirobot_fk_jacobians(*q)
    assert len(values) == gen.FK_JACOBIANS_SIZE and values[: gen.FK_SIZE] == pytest.approx(gen.umirobot_fk(*q))
    pose, Jt, Jr = UMIRobot().fkine_and_jacobians(q)
    assert Jt.ravel().tolist() == list(values[gen.TRANSLATION_JACOBIAN])
    assert Jr.ravel().tolist() == list(values[gen.ROTATION_JACOBIAN])
    assert not hasattr(UMIRobot(), "_cache_key")  # no state: every call computes afresh


def test_fast_path_accepts_lists_tuples_and_int_arrays():
    robot = UMIRobot()
    q = [0, 1, 0, -1, 0]
    ref = robot.fkine(np.array(q, dtype=float))
    for variant in (q, tuple(q), np.array(q), np.array(q, dtype=np.float32)):
        pose = robot.fkine(variant)
        assert np.allclose(pose.translation, ref.translation, atol=1e-7)
        assert robot.fkine_and_jacobians(variant)[1].shape == (4, 5)
    with pytest.raises(ValueError, match="shape"):
        robot.fkine_and_jacobians(np.zeros((2, 5)))
    with pytest.raises(ValueError, match="NaN or inf"):
        robot.fkine_and_jacobians((0, 0, 1e308, 1e308, 0.0 * float("inf")))
