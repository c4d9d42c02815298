"""The viewer layer: the meshcat model of the arm, its scene, and where its commands go.

The viewer builds meshcat's own commands and sends them to a
:class:`~umirobot_edu.viz.sink.CommandSink`; the meshcat server process is
the default sink. Imports :mod:`umirobot_edu.maths` (the robot description)
and :mod:`umirobot_edu.course.safe_files` only.
"""
from .sink import CommandLog, CommandSink, ViewerError
from .viewer import Viewer

__all__ = ["Viewer", "ViewerError", "CommandSink", "CommandLog"]
