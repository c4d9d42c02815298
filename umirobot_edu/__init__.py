"""umirobot-edu: a teaching library for the UMIRobot, a low-cost 5-DoF arm.

The names most lectures need are importable from here::

    from umirobot_edu import UMIRobot, connect, QPController, Viewer

The library is layered; each subpackage imports only the ones below it
(``docs/architecture.md``):

=============  ==============================================================
``maths``      quaternions, DH tables, the UMIRobot model and its description
``control``    task-space errors, the QP controller, joint-space control, loops
``arms``       one ``Arm`` interface: simulated, serial, emulated, shared
``teleop``     calibration, masters, the teleoperation loop, recordings
``viz``        the meshcat viewer and its scene
``ui``         every ipywidgets piece: panel, calibration, quiz, status
``course``     the student's side of the course: launcher, self-checks, quiz files
=============  ==============================================================

The instructor's tools (grading, the student edition, quiz keys and grades, the
hub) are ``umirobot_edu.instructor``, which none of the above imports and the
student edition does not ship.
"""
from __future__ import annotations

import importlib

from .arms import Arm, ArmDisconnected, ArmError, ArmState, connect
from .maths import DHTable, Pose, SerialManipulator, UMIRobot

__version__ = "0.1.0"

#: names loaded on first use: their modules import cvxpy, meshcat or ipywidgets (~1 s each)
_LAZY = {
    "QPController": "control", "switching_rotation_error": "control", "JointSpaceController": "control",
    "simulate": "control", "SolverError": "control",
    "Viewer": "viz", "ControlPanel": "ui",
    "Calibration": "teleop", "Teleoperation": "teleop", "JointSpaceMaster": "teleop",
    "TaskSpaceMaster": "teleop", "load_recording": "teleop", "session_figures": "teleop",
}

__all__ = [
    "Arm", "ArmDisconnected", "ArmError", "ArmState", "connect",
    "DHTable", "Pose", "SerialManipulator", "UMIRobot", *_LAZY,
]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'umirobot_edu' has no attribute {name!r}")
