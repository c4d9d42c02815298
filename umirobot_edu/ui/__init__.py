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
from .calibration_widget import CalibrationWidget
from .master_inputs import SimulatedInputs
from .panel import ControlPanel, EmergencyStopActive
from .teleop_status import teleoperation_status
from .widget_view import WidgetSink, widget_viewer

__all__ = ["ControlPanel", "CalibrationWidget", "EmergencyStopActive", "SimulatedInputs", "teleoperation_status",
           "WidgetSink", "widget_viewer"]
