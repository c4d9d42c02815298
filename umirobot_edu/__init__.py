"""umirobot-edu: a teaching library for the UMIRobot, a low-cost 5-DoF arm.

The names most lectures need are importable from here::

    from umirobot_edu import UMIRobot, connect, QPController, Viewer
"""
import importlib

from .arm import Arm, ArmDisconnected, ArmError, ArmState, connect
from .kinematics import DHTable, Pose, SerialManipulator, UMIRobot

__version__ = "0.1.0"

#: names loaded on first use: their modules import cvxpy, meshcat or ipywidgets (~1 s each)
_LAZY = {
    "QPController": "control", "switching_rotation_error": "control", "JointSpaceController": "control",
    "simulate": "control", "SolverError": "control",
    "Viewer": "viz", "ControlPanel": "widgets",
    "Calibration": "calibration", "Teleoperation": "teleop", "JointSpaceMaster": "teleop",
    "TaskSpaceMaster": "teleop", "load_recording": "recording", "session_figures": "recording",
}

__all__ = [
    "Arm", "ArmDisconnected", "ArmError", "ArmState", "connect",
    "DHTable", "Pose", "SerialManipulator", "UMIRobot", *_LAZY,
]


def __getattr__(name):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'umirobot_edu' has no attribute {name!r}")
