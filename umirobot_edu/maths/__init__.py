"""The maths layer: quaternions, DH tables, the UMIRobot model and its description.

numpy and sympy only; no I/O, no state. Every layer above reads the robot from here.

=================  ==================================================================
``quaternion``     quaternion algebra on ``[w, x, y, z]`` arrays
``dh``             ``DHTable``, ``dh_transform``, ``Pose``, ``check_q``, ``SerialManipulator``, ``manipulability``
``umirobot``       ``UMIRobot`` and its two tables (the code's and the paper's)
``description``    joint limits, servos, table height, grasp point: the robot's facts
``urdf``           a DH table as a URDF document
``symbolic``       the same kinematics in sympy (lectures 08, 09)
``codegen``        the generator of ``_generated.py``, the fast code ``UMIRobot`` runs
=================  ==================================================================

``symbolic`` and ``codegen`` import sympy (slow): import them by name when needed.
"""
from . import quaternion
from .description import GRIPPER_LIMIT_RAD, JOINT_LIMIT_RAD, TABLE_TOP_Z_M
from .dh import DHTable, Pose, SerialManipulator, check_q, dh_transform, manipulability
from .umirobot import UMIROBOT_DH, UMIROBOT_PAPER_DH, UMIRobot

__all__ = [
    "quaternion", "DHTable", "Pose", "SerialManipulator", "check_q", "dh_transform", "manipulability",
    "UMIRobot", "UMIROBOT_DH", "UMIROBOT_PAPER_DH", "JOINT_LIMIT_RAD", "GRIPPER_LIMIT_RAD", "TABLE_TOP_Z_M",
]
