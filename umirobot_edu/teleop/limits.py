"""The follower's limits, for every target the teleoperation layer (and the panel) sends.

A target is sent as whole servo degrees, ``deg = round(180/pi * q)`` (see
:func:`umirobot_edu.arms.base.targets_to_degrees`). Clipping ``q`` into
``[q_min, q_max]`` is therefore not quite enough when a model's limits are
not whole degrees: ``q_max = 1.5 rad`` (85.94 degrees) rounds up to 86
degrees, beyond the limit. :func:`commandable_joints` clips, then pulls such a
joint back to the last whole degree inside its range, so the command the arm
receives is within the limits too.

The joint and gripper limits (+/- pi/2) are the servos' (``docs/robot-facts.md``),
defined once in :mod:`umirobot_edu.maths.description`.

The table is a limit too: :func:`guard_table` keeps the flange above
:data:`TABLE_GUARD_Z_M`, the table top plus :data:`TABLE_MARGIN_M`, by adding
the controller's table-plane row
(:meth:`umirobot_edu.control.qp.QPController.keep_above_table`). The panel's
jog and :class:`~umirobot_edu.teleop.masters.TaskSpaceMaster` do so by default.
"""
from __future__ import annotations

import math

import numpy as np

from umirobot_edu.maths.description import GRASP_OFFSET_M, GRIPPER_LIMIT_RAD, JOINT_LIMIT_RAD, TABLE_TOP_Z_M

__all__ = ["commandable_joints", "commandable_gripper", "JOINT_LIMIT_RAD", "GRIPPER_LIMIT_RAD",
           "TABLE_MARGIN_M", "TABLE_GUARD_Z_M", "guard_table"]

#: How far above the table top the flange (the wrist axis, the last DH frame) is kept (m).
#: The default gripper reaches ``GRASP_OFFSET_M`` = 0.0585 m from the flange to the middle of
#: its fingers (docs/robot-facts.md; :mod:`umirobot_edu.maths.description`): with the gripper
#: pointing straight down, the pick-and-place pose, the middle of the fingers can reach the
#: table top, while the palm and the wrist servo stay above it. The fingertips, 0.0225 m
#: further, can touch the table there: picking a flat object needs that. In any other
#: orientation more is left. The guard holds for the targets; the arm rounds them to whole
#: degrees and slews each servo on its own (1 degree per loop), which takes its flange a few
#: millimetres off the targets' path (2.4 mm below the plane in a test), well inside the margin.
TABLE_MARGIN_M = GRASP_OFFSET_M
#: The plane the flange is kept above (m, base frame): ``TABLE_TOP_Z_M + TABLE_MARGIN_M``.
TABLE_GUARD_Z_M = TABLE_TOP_Z_M + TABLE_MARGIN_M

_TOL_DEG = 1e-9


def commandable_joints(q, q_min, q_max) -> np.ndarray:
    """``q`` clipped into ``[q_min, q_max]`` (and +/- ``JOINT_LIMIT_RAD``) so its whole degrees stay inside too.

    Parameters
    ----------
    q, q_min, q_max : array_like, shape (n,)
        Joint targets and limits, radians; ``q`` must be finite.

    Returns
    -------
    (n,) ndarray
        ``clip(q, lo, hi)`` with ``lo = max(q_min, -JOINT_LIMIT_RAD)`` and
        ``hi = min(q_max, JOINT_LIMIT_RAD)``; a joint whose rounded degree
        would fall outside ``[ceil(deg lo), floor(deg hi)]`` is set to that
        whole degree instead. Joints well inside their range are unchanged.
    """
    lo = np.maximum(np.asarray(q_min, dtype=float), -JOINT_LIMIT_RAD)
    hi = np.minimum(np.asarray(q_max, dtype=float), JOINT_LIMIT_RAD)
    out = np.clip(np.asarray(q, dtype=float), lo, hi)
    deg = np.rint(np.degrees(out))  # the arm sends round-half-even whole degrees
    deg_lo = np.ceil(np.degrees(lo) - _TOL_DEG)
    deg_hi = np.floor(np.degrees(hi) + _TOL_DEG)
    out = np.where(deg > deg_hi, np.radians(deg_hi), out)
    return np.where(deg < deg_lo, np.radians(deg_lo), out)


def commandable_gripper(gripper: float) -> float:
    """The gripper angle clipped into +/- ``GRIPPER_LIMIT_RAD`` (radians); must be finite."""
    g = float(gripper)
    if not math.isfinite(g):
        raise ValueError(f"the gripper target must be a finite angle (rad), got {gripper!r}")
    return min(max(g, -GRIPPER_LIMIT_RAD), GRIPPER_LIMIT_RAD)


def guard_table(controller, height_m: float = TABLE_GUARD_Z_M):
    """Make ``controller`` keep the flange above ``z = height_m`` (m); returns the constraint.

    Adds :meth:`~umirobot_edu.control.qp.QPController.keep_above_table` unless
    the controller already has that very plane (so a controller shared by a
    jog and a master gets one row, not two).

    Parameters
    ----------
    controller : QPController
        The controller to guard.
    height_m : float
        The plane (m, base frame); default :data:`TABLE_GUARD_Z_M`.
    """
    height = float(height_m)
    if not math.isfinite(height):
        raise ValueError(f"the table guard's height must be a finite number of metres, got {height_m!r}")
    if not (hasattr(controller, "constraints") and hasattr(controller, "keep_above_table")):
        raise TypeError(f"cannot keep the flange above the table with {type(controller).__name__}: it has no "
                        "keep_above_table() (a QPController has); pass table_guard_z_m=None to opt out")
    probe = f"flange above z = {height:g} m"  # the name table_plane_constraint gives this plane
    for c in controller.constraints:
        if c.name == probe:
            return c
    return controller.keep_above_table(height)
