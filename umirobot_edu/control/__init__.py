"""The control layer: task-space errors, the QP controller, joint-space control, loops.

Imports only :mod:`umirobot_edu.maths`. One module per concept:

- :mod:`.errors`: ``translation_error``, ``switching_rotation_error`` and its Jacobian,
  ``rotation_angle_error``;
- :mod:`.constraints`: ``W u <= w`` rows (``LinearConstraint``, ``table_plane_constraint``),
  ``SolverError`` and the check of every solution;
- :mod:`.qp`: ``QPController`` and ``qp_matrices``, the readable QP; :mod:`.qp_fast`, the
  same QP fused for quadprog; :mod:`.qp_cvxpy`, the same QP in cvxpy (loaded on demand);
- :mod:`.joint_space`: ``JointSpaceController``;
- :mod:`.loop`: ``integrate`` (one step ``q + u T`` inside the limits) and ``simulate``.
"""
from .constraints import LIMIT_MARGIN, LinearConstraint, SolverError, table_plane_constraint
from .errors import rotation_angle_error, switching_error_jacobian, switching_rotation_error, translation_error
from .joint_space import JointSpaceController
from .loop import SimulationResult, integrate, simulate
from .qp import QPController

__all__ = ["JointSpaceController", "LIMIT_MARGIN", "LinearConstraint", "QPController", "SimulationResult",
           "SolverError", "integrate", "rotation_angle_error", "simulate", "switching_error_jacobian",
           "switching_rotation_error", "table_plane_constraint", "translation_error"]
