"""The people-facing widgets: the only package that imports ipywidgets.

=======================  ==========================================================
``panel``                :class:`ControlPanel`, which puts the pieces below together
``connection``           the arm picker (simulated, emulated, serial ports)
``sliders``              the joint and gripper sliders (whole degrees)
``jog``                  task-space jogging with the QP controller, above the table
``estop``                the STOP toggle and the keyboard stop box
``status``               the panel's status line
``master_inputs``        sliders that play a simulated board's master device
``readouts``             live potentiometer, button and servo readouts
``calibration_widget``   :class:`CalibrationWidget`, a potentiometer sweep
``teleop_status``        :func:`teleoperation_status`, a live teleoperation line
``quiz_widget``          the weekly quizzes
``widget_view``          :func:`widget_viewer`, the live 3-D view over the widget channel
=======================  ==========================================================

May import every layer below.
"""
from __future__ import annotations

import importlib

#: public name -> the module that defines it; loaded on first use, so that a lecture's
#: ``from umirobot_edu.ui.quiz_widget import show_quiz`` does not pay for the panel, the
#: controller and meshcat
_NAMES = {
    "CalibrationWidget": "calibration_widget", "SimulatedInputs": "master_inputs",
    "ControlPanel": "panel", "EmergencyStopActive": "panel", "teleoperation_status": "teleop_status",
    "WidgetSink": "widget_view", "widget_viewer": "widget_view",
}

__all__ = list(_NAMES)


def __getattr__(name: str):
    if name in _NAMES:
        return getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
