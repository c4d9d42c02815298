"""umirobot-edu: a teaching library for the UMIRobot, a low-cost 5-DoF arm.

The names most lectures need are importable from here::

    from umirobot_edu import UMIRobot, connect, QPController
"""
from .arm import Arm, ArmDisconnected, ArmError, ArmState, connect
from .kinematics import DHTable, Pose, SerialManipulator, UMIRobot

__version__ = "0.1.0"

__all__ = [
    "Arm", "ArmDisconnected", "ArmError", "ArmState", "connect",
    "DHTable", "Pose", "SerialManipulator", "UMIRobot",
    "QPController", "switching_rotation_error", "JointSpaceController", "simulate", "SolverError",
    "Viewer", "ControlPanel",
]

_CONTROL_NAMES = ("QPController", "switching_rotation_error", "JointSpaceController", "simulate", "SolverError")


def __getattr__(name):
    # the controller pulls in cvxpy lazily (importing it costs ~1 s)
    if name in _CONTROL_NAMES:
        from . import control

        return getattr(control, name)
    if name == "Viewer":  # meshcat starts a server: only when asked for
        from .viz import Viewer

        return Viewer
    if name == "ControlPanel":
        from .widgets import ControlPanel

        return ControlPanel
    raise AttributeError(f"module 'umirobot_edu' has no attribute {name!r}")
