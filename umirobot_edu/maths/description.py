"""The UMIRobot's description: the one place the layers above read the robot's facts from.

Joint limits, the servos and their sizes, the table the arm stands on and the
grasp point of the default gripper. The DH tables themselves live in
:mod:`umirobot_edu.maths.umirobot`; every value here is a fact about the kit
(``docs/robot-facts.md``) or a measurement of it, never a drawing choice
(colours and the like stay in :mod:`umirobot_edu.viz`).

Frames: the base frame has x forward, z up, its origin on the base servo's
shaft at the top of that servo; the flange frame is the last DH frame (frame 5,
the one ``q4`` turns).

>>> round(JOINT_LIMIT_RAD, 4), round(math.degrees(JOINT_LIMIT_RAD))
(1.5708, 90)
>>> round(TABLE_TOP_Z_M, 4)
-0.0489
>>> GRASP_POINT_IN_FLANGE_M
(0.0, -0.0585, 0.0)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = [
    "JOINT_ROLES",
    "N_JOINTS", "JOINT_LIMIT_RAD", "GRIPPER_LIMIT_RAD", "Q_MIN_RAD", "Q_MAX_RAD",
    "ServoBody", "MG996R", "SG90", "JOINT_SERVOS", "GRIPPER_SERVO",
    "SERVO_BOSS_HEIGHT_M", "SERVO_HORN_THICKNESS_M", "BASE_PLATE_HEIGHT_M", "TABLE_TOP_Z_M",
    "LINK_WIDTH_M", "FINGER_SIZE_M", "GRIPPER_MAX_OPENING_M", "PALM_TO_FINGERS_M",
    "GRASP_OFFSET_M", "GRASP_POINT_IN_FLANGE_M",
]

#: Revolute joints q0..q4 (the gripper's servo is not part of the kinematic model).
N_JOINTS = 5

#: What each joint does, q0..q4: q3 turns about the forearm's own axis (a roll: the gripper's
#: approach direction does not change), q4 about an axis across the wrist (a pitch: it tilts the
#: gripper). tests/test_joint_names.py computes both from the DH table.
JOINT_ROLES = ("base", "shoulder", "elbow", "forearm roll", "wrist pitch")

#: Every joint is limited to +/- pi/2 rad (docs/robot-facts.md): the servos' +/- 90 degrees,
#: with joint angle in degrees == servo command. The one definition of this limit.
JOINT_LIMIT_RAD = math.pi / 2

#: The gripper's servo (servo 5) has the same range: -pi/2 closed .. +pi/2 fully open.
GRIPPER_LIMIT_RAD = JOINT_LIMIT_RAD

#: Lower and upper joint limits, one per joint (radians).
Q_MIN_RAD: tuple[float, ...] = (-JOINT_LIMIT_RAD,) * N_JOINTS
Q_MAX_RAD: tuple[float, ...] = (JOINT_LIMIT_RAD,) * N_JOINTS


@dataclass(frozen=True)
class ServoBody:
    """The outside of a hobby servo (typical datasheet sizes, metres).

    Attributes
    ----------
    name : str
        The servo's model.
    length_m, width_m, height_m : float
        The body: length along the mounting tabs, width, height along the output shaft.
    shaft_from_end_m : float
        The output shaft's distance from the near end of the body (along the length).
    tab_length_m : float
        End to end length of the mounting tabs.
    tab_below_top_m : float
        How far below the top face the tabs sit.
    boss_radius_m, horn_radius_m : float
        The shaft boss on top of the body, and the round horn on the shaft.
    stall_torque_nm : float
        Stall torque at 4.8 V (typical datasheet value).
    speed_rad_s : float
        No-load speed at 4.8 V (typical); the firmware slews slower, 1 degree per loop.

    Examples
    --------
    >>> MG996R.height_m, SG90.height_m
    (0.0429, 0.031)
    >>> round(MG996R.stall_torque_nm, 3), round(MG996R.speed_rad_s, 2)
    (0.922, 6.16)
    """

    name: str
    length_m: float
    width_m: float
    height_m: float
    shaft_from_end_m: float
    tab_length_m: float
    tab_below_top_m: float
    boss_radius_m: float
    horn_radius_m: float
    stall_torque_nm: float
    speed_rad_s: float


_KGF_CM_NM = 9.80665 * 0.01  # 1 kgf cm in N m: datasheets give servo torques in kgf cm
_PER_60_DEG = math.pi / 3  # datasheets give speeds as seconds per 60 degrees


#: The four strong servos of joints q0..q3.
MG996R = ServoBody("MG996R", length_m=0.0407, width_m=0.0197, height_m=0.0429, shaft_from_end_m=0.0102,
                   tab_length_m=0.0545, tab_below_top_m=0.0105, boss_radius_m=0.0060, horn_radius_m=0.0110,
                   stall_torque_nm=9.4 * _KGF_CM_NM, speed_rad_s=_PER_60_DEG / 0.17)
#: The two micro servos: q4 (the wrist pitch: tilts the gripper) and servo 5 (opens and closes it).
SG90 = ServoBody("SG90", length_m=0.0222, width_m=0.0118, height_m=0.0310, shaft_from_end_m=0.0059,
                 tab_length_m=0.0322, tab_below_top_m=0.0085, boss_radius_m=0.0035, horn_radius_m=0.0070,
                 stall_torque_nm=1.8 * _KGF_CM_NM, speed_rad_s=_PER_60_DEG / 0.10)

#: The servo driving each joint q0..q4.
JOINT_SERVOS: tuple[ServoBody, ...] = (MG996R, MG996R, MG996R, MG996R, SG90)
#: The servo of the gripper (servo index 5).
GRIPPER_SERVO = SG90

#: Height of the shaft boss above a servo's top face, and thickness of its horn.
SERVO_BOSS_HEIGHT_M = 0.004
SERVO_HORN_THICKNESS_M = 0.0025

#: The base plate under the base servo.
BASE_PLATE_HEIGHT_M = 0.006

#: The table top in the base frame: the base frame's origin sits on top of the base servo,
#: which stands on the base plate, which stands on the table.
TABLE_TOP_Z_M = -(MG996R.height_m + BASE_PLATE_HEIGHT_M)

#: Width of the printed links (their side plates), for simple drawings and URDF visuals.
LINK_WIDTH_M = 0.024

#: The default gripper's parallel fingers: length (away from the palm), thickness, height.
FINGER_SIZE_M = (0.045, 0.004, 0.014)
#: Distance between the fingers' inner faces with servo 5 at +pi/2 (fully open).
GRIPPER_MAX_OPENING_M = 0.060
#: From the flange (the wrist axis) to the palm's front face, where the fingers start.
PALM_TO_FINGERS_M = 0.036

#: The grasp point, the middle of the fingers, is this far from the flange along the flange's -y axis
#: (``PALM_TO_FINGERS_M + FINGER_SIZE_M[0] / 2``, written out so that it prints as 0.0585).
GRASP_OFFSET_M = 0.0585
#: The grasp point in the flange frame: ``p_grasp = t + R(r) GRASP_POINT_IN_FLANGE_M``.
GRASP_POINT_IN_FLANGE_M = (0.0, -GRASP_OFFSET_M, 0.0)
