"""The control layer: task-space errors, the QP controller, joint-space control, loops.

Imports only :mod:`umirobot_edu.maths`.
"""
from .qp import (JointSpaceController, LinearConstraint, QPController, SimulationResult, SolverError,
                 rotation_angle_error, simulate, switching_error_jacobian, switching_rotation_error,
                 table_plane_constraint)

__all__ = ["JointSpaceController", "LinearConstraint", "QPController", "SimulationResult", "SolverError",
           "rotation_angle_error", "simulate", "switching_error_jacobian", "switching_rotation_error",
           "table_plane_constraint"]
