"""The teleoperation layer: calibration, masters, the loop, recordings and the judges' figures.

Written against :class:`umirobot_edu.arms.Arm` only; imports maths, control, arms
and :mod:`umirobot_edu.course.safe_files`.
"""
from .calibration import Calibration, CalibrationError, CalibrationSweep, load_calibration
from .loop import JointSpaceMaster, Master, TaskSpaceMaster, Teleoperation, TeleoperationError
from .recording import Recorder, Recording, RecordingError, load_recording, session_figures

__all__ = ["Calibration", "CalibrationError", "CalibrationSweep", "load_calibration", "JointSpaceMaster",
           "Master", "TaskSpaceMaster", "Teleoperation", "TeleoperationError", "Recorder", "Recording",
           "RecordingError", "load_recording", "session_figures"]
