"""The teleoperation layer: calibration, masters, the loop, recordings and the judges' figures.

=================  ==============================================================
``calibration``    the potentiometer map of a master device, its file
``sweep``          the calibration sweep (robust spans from turned knobs)
``masters``        input filter, joint-space and task-space masters
``limits``         the follower's limits, whole degrees and the table included
``estop``          :class:`EmergencyStop`, the latch the loop and the panel share
``loop``           :class:`Teleoperation`, the loop from master to follower
``recording``      recording, saving, loading and replaying a session
``figures``        the judges' figures of a recording (completion time, jerk)
=================  ==============================================================

Written against :class:`umirobot_edu.arms.Arm` and its capabilities only;
imports maths, control, arms and :mod:`umirobot_edu.course.safe_files`. The
widgets (calibration, live status) are in :mod:`umirobot_edu.ui`.
"""
from .calibration import Calibration, CalibrationError, ChannelCalibration, load_calibration
from .estop import EmergencyStop, EmergencyStopPressed
from .figures import SessionFigures, mean_squared_jerk, session_figures
from .loop import Teleoperation, TeleoperationError
from .masters import InputFilter, JointSpaceMaster, Master, TaskSpaceMaster
from .recording import Recorder, Recording, RecordingError, load_recording, replay
from .sweep import CalibrationSweep, running_median

__all__ = ["Calibration", "CalibrationError", "CalibrationSweep", "load_calibration", "JointSpaceMaster",
           "Master", "TaskSpaceMaster", "Teleoperation", "TeleoperationError", "Recorder", "Recording",
           "RecordingError", "load_recording", "session_figures",
           # also importable from here since the split into small modules
           "ChannelCalibration", "running_median", "InputFilter", "SessionFigures", "mean_squared_jerk",
           "replay", "EmergencyStop", "EmergencyStopPressed"]
