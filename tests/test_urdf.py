"""robot.to_urdf() read by pinocchio (an independent URDF parser and kinematics library)."""
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from conftest import reference_library

from umirobot_edu import UMIRobot
from umirobot_edu.maths import quaternion as Q
from umirobot_edu.maths.description import JOINT_LIMIT_RAD, JOINT_SERVOS
from umirobot_edu.maths.dh import DHTable, SerialManipulator
from umirobot_edu.maths.urdf import to_urdf

pin = reference_library("pinocchio")  # in the test extra (not on Windows: tests/conftest.py says why)

ROBOTS = {"umirobot": UMIRobot, "paper": UMIRobot.paper}


def pinocchio_model(robot):
    model = pin.buildModelFromXML(robot.to_urdf())
    return model, model.createData(), model.getFrameId("flange")


@pytest.mark.parametrize("name", ROBOTS)
def test_flange_pose_matches_pinocchio(name):
    robot = ROBOTS[name]()
    model, data, flange = pinocchio_model(robot)
    assert model.nq == robot.n == 5
    for q in np.random.default_rng(7).uniform(-math.pi, math.pi, size=(200, 5)):
        pin.framesForwardKinematics(model, data, q)
        assert np.allclose(data.oMf[flange].homogeneous, robot.fkine(q).as_matrix(), atol=1e-12, rtol=0)


@pytest.mark.parametrize("name", ROBOTS)
def test_jacobians_match_pinocchio(name):
    # pinocchio's frame Jacobian (world-aligned): v = J_v q_dot, w = J_w q_dot; with r_dot = 1/2 w r
    # (w as a pure quaternion): J_t = [0; J_v] and J_r = 1/2 H-(r) [0; J_w]
    robot = ROBOTS[name]()
    model, data, flange = pinocchio_model(robot)
    for q in np.random.default_rng(8).uniform(-math.pi, math.pi, size=(50, 5)):
        pose, Jt, Jr = robot.fkine_and_jacobians(q)
        J = pin.computeFrameJacobian(model, data, q, flange, pin.LOCAL_WORLD_ALIGNED)
        assert np.allclose(Jt[1:], J[:3], atol=1e-12, rtol=0) and np.all(Jt[0] == 0)
        Jw = np.vstack([np.zeros((1, 5)), J[3:]])
        assert np.allclose(Jr, 0.5 * Q.hamilton_minus(pose.rotation) @ Jw, atol=1e-12, rtol=0)


def test_joint_limits_and_servo_ratings_reach_pinocchio():
    model, _, _ = pinocchio_model(UMIRobot())
    assert np.array_equal(model.lowerPositionLimit, np.full(5, -JOINT_LIMIT_RAD))
    assert np.array_equal(model.upperPositionLimit, np.full(5, JOINT_LIMIT_RAD))
    assert np.allclose(model.effortLimit, [s.stall_torque_nm for s in JOINT_SERVOS])
    assert np.allclose(model.velocityLimit, [s.speed_rad_s for s in JOINT_SERVOS])


def test_custom_table_and_its_limits():
    dh = DHTable(theta=(0.3, 0), d=(0.1, 0), a=(0.2, 0.15), alpha=(math.pi / 2, 0),
                 q_min=(-1.0, -0.5), q_max=(2.0, 0.25), name="two")
    robot = SerialManipulator(dh)
    model, data, flange = pinocchio_model(robot)
    assert model.lowerPositionLimit.tolist() == [-1.0, -0.5] and model.upperPositionLimit.tolist() == [2.0, 0.25]
    for q in np.random.default_rng(9).uniform(-1, 1, size=(20, 2)):
        pin.framesForwardKinematics(model, data, q)
        assert np.allclose(data.oMf[flange].homogeneous, robot.fkine(q).as_matrix(), atol=1e-12, rtol=0)


def test_document_shape():
    root = ET.fromstring(UMIRobot().to_urdf())
    assert root.tag == "robot" and root.get("name") == "umirobot"
    links = [link.get("name") for link in root.iter("link")]
    assert {"base_link", "flange", *(f"link_{k}" for k in range(1, 6))} <= set(links)
    revolute = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    assert [j.find("axis").get("xyz") for j in revolute] == ["0 0 1"] * 5
    assert all(j.find("limit").get(k) for j in revolute for k in ("lower", "upper", "effort", "velocity"))
    # every visual has a geometry with positive sizes
    for geometry in root.iter("geometry"):
        (shape,) = list(geometry)
        sizes = [float(v) for key in ("radius", "length", "size") for v in shape.get(key, "").split()]
        assert sizes and all(v > 0 for v in sizes), ET.tostring(shape)


def test_bad_arguments_say_what_was_expected():
    with pytest.raises(ValueError, match="joint_radii_m must be 5 positive numbers"):
        to_urdf(UMIRobot().dh, joint_radii_m=[0.01] * 4)
    with pytest.raises(ValueError, match="link_width_m must be a positive length"):
        to_urdf(UMIRobot().dh, link_width_m=0.0)
