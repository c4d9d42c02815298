"""The viewer layer: the meshcat model of the arm, its scene and the server it talks to.

Imports :mod:`umirobot_edu.maths` (the robot description) only.
"""
from .server import ViewerError
from .viewer import Viewer

__all__ = ["Viewer", "ViewerError"]
