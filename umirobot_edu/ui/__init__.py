"""The people-facing widgets: the only package that imports ipywidgets.

Control panel, calibration widget, quiz widget. May import every layer below.
"""
from .panel import ControlPanel

__all__ = ["ControlPanel"]
