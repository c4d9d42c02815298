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
``course``     launcher, self-checks, safe files, grading, quizzes
=============  ==============================================================
"""
from __future__ import annotations

import importlib
import importlib.abc
import sys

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

#: the flat modules of version 0.1 and where they live now
MOVED = {
    "quaternion": "maths.quaternion", "kinematics": "maths.umirobot", "kinematics_codegen": "maths.codegen",
    "_kinematics_generated": "maths._generated", "control_cvxpy": "control.qp_cvxpy",
    "arm": "arms", "sim": "arms.sim", "serial_arm": "arms.serial_arm", "protocol": "arms.protocol",
    "emulator": "arms.emulator", "firmware": "arms.firmware", "shared_arm": "arms.shared",
    "remote": "arms.remote", "calibration": "teleop.calibration", "calibration_widget": "ui.calibration_widget",
    "recording": "teleop.recording", "viz_scene": "viz.scene", "viz_server": "viz.server",
    "widgets": "ui.panel", "quiz_widget": "ui.quiz_widget", "selfcheck": "course.selfcheck",
    "safe_files": "course.safe_files", "grading": "course.grading", "grading_runner": "course.grading.runner",
    "grading_sandbox": "course.grading.sandbox", "grading_child": "course.grading.child",
    "grading_checks": "course.grading.checks", "grading_gradescope": "course.grading.gradescope",
    "quiz": "course.quiz", "quiz_student": "course.quiz.student", "quiz_grade": "course.quiz.grade",
    "quiz_export": "course.quiz.export",
}


class _MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Turn an import of an old flat path into an ImportError naming the new one (no shims)."""

    def find_spec(self, fullname, path=None, target=None):
        prefix, _, rest = fullname.partition(".")
        if prefix == __name__ and rest in MOVED:
            raise ImportError(f"{fullname} moved to {__name__}.{MOVED[rest]} in version 0.2: "
                              f"import from there (or the public names in 'umirobot_edu')", name=fullname)
        return None


if not any(isinstance(f, _MovedModuleFinder) for f in sys.meta_path):
    sys.meta_path.insert(0, _MovedModuleFinder())


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'umirobot_edu' has no attribute {name!r}")
