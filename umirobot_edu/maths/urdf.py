"""A DH chain as a URDF document (``robot.to_urdf()``), for tools that read URDF (pinocchio, RViz, ...).

Standard DH joint ``i`` is ``Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``. URDF turns a
revolute joint about an axis of its own frame, after the joint's fixed ``origin``
(``Trans(xyz) Rot(rpy)``). So each DH row becomes two joints::

    joint_i       revolute, axis z, origin rpy = (0, 0, theta_i)      link_{i-1} -> joint_i_link
    joint_i_dh    fixed, origin xyz = (a_i, 0, d_i), rpy = (alpha_i, 0, 0)   joint_i_link -> link_i

``link_i`` is DH frame ``i`` (``base_link`` is frame 0), and a fixed joint adds the
``flange`` frame on the last one. Visuals are simple: a cylinder on each joint
axis and a box along each link's ``d`` and ``a``, sized from
:mod:`umirobot_edu.maths.description`.

This module reads a table's columns only (any object with ``theta, d, a, alpha,
q_min, q_max, name``), so :mod:`umirobot_edu.maths.dh` can offer it as a method.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence

from .description import LINK_WIDTH_M, MG996R

__all__ = ["to_urdf", "DEFAULT_EFFORT_NM", "DEFAULT_VELOCITY_RAD_S"]

#: URDF needs an effort and a velocity limit per revolute joint: by default the MG996R's.
DEFAULT_EFFORT_NM = MG996R.stall_torque_nm
DEFAULT_VELOCITY_RAD_S = MG996R.speed_rad_s


def _num(value: float) -> str:
    """A float written so that it reads back exactly (``repr``), zeros as ``0``."""
    value = float(value)
    return "0" if value == 0 else repr(value)


def _triple(x: float, y: float, z: float) -> str:
    return " ".join(_num(v) for v in (x, y, z))


def _visual(link: ET.Element, geometry: ET.Element, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), color="grey"):
    visual = ET.SubElement(link, "visual")
    ET.SubElement(visual, "origin", xyz=_triple(*xyz), rpy=_triple(*rpy))
    ET.SubElement(ET.SubElement(visual, "geometry"), geometry.tag, geometry.attrib)
    ET.SubElement(visual, "material", name=color)


def to_urdf(
    dh,
    name: str | None = None,
    joint_radii_m: Sequence[float] | None = None,
    link_width_m: float = LINK_WIDTH_M,
    effort_nm: Sequence[float] | None = None,
    velocity_rad_s: Sequence[float] | None = None,
) -> str:
    """The DH chain as URDF XML: links, revolute joints with their limits, simple visuals.

    Parameters
    ----------
    dh : DHTable
        The table (its ``q_min``/``q_max`` become each joint's ``<limit lower upper>``).
    name : str, optional
        The robot's name; default ``dh.name``.
    joint_radii_m : sequence of float, optional
        Radius of each joint's cylinder; default half the link width.
    link_width_m : float
        Cross-section of the links' boxes and cylinders.
    effort_nm, velocity_rad_s : sequence of float, optional
        Each joint's ``<limit effort velocity>``; default the MG996R's stall torque and speed.

    Returns
    -------
    str
        The URDF document (``<robot>`` root), DH frame ``i`` as link ``link_i`` and
        the flange as link ``flange``.

    Raises
    ------
    ValueError
        If a per-joint sequence does not have one entry per joint, or a size is not positive.

    Examples
    --------
    >>> from umirobot_edu.maths.dh import DHTable
    >>> xml = to_urdf(DHTable((0,), (0.1,), (0.2,), (-math.pi / 2,), (-1,), (1,), name="one"))
    >>> root = ET.fromstring(xml)
    >>> [j.get("name") + ":" + j.get("type") for j in root.iter("joint")]
    ['joint_1:revolute', 'joint_1_dh:fixed', 'flange_joint:fixed']
    >>> root.find("joint/limit").attrib["lower"], root.find("joint[@name='joint_1_dh']/origin").attrib
    ('-1.0', {'xyz': '0.2 0 0.1', 'rpy': '-1.5707963267948966 0 0'})
    """
    n = len(dh.theta)

    def per_joint(values, default, what):
        values = [default] * n if values is None else [float(v) for v in values]
        if len(values) != n or not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError(f"{what} must be {n} positive numbers (one per joint), got {values}")
        return values

    if not (math.isfinite(link_width_m) and link_width_m > 0):
        raise ValueError(f"link_width_m must be a positive length in metres, got {link_width_m}")
    radii = per_joint(joint_radii_m, link_width_m / 2, "joint_radii_m")
    efforts = per_joint(effort_nm, DEFAULT_EFFORT_NM, "effort_nm")
    velocities = per_joint(velocity_rad_s, DEFAULT_VELOCITY_RAD_S, "velocity_rad_s")

    robot = ET.Element("robot", name=name or dh.name)
    for color, rgba in (("grey", "0.3 0.3 0.3 1"), ("orange", "0.94 0.54 0.14 1")):
        ET.SubElement(ET.SubElement(robot, "material", name=color), "color", rgba=rgba)
    ET.SubElement(robot, "link", name="base_link")
    parent_name = "base_link"
    for i in range(n):
        k = i + 1
        theta, d, a, alpha = dh.theta[i], dh.d[i], dh.a[i], dh.alpha[i]
        # the joint's own frame, after Rz(theta + q): the servo on its axis, the link along d then a
        moving = ET.SubElement(robot, "link", name=f"joint_{k}_link")
        _visual(moving, ET.Element("cylinder", radius=_num(radii[i]), length=_num(2 * radii[i])))
        if d != 0:
            _visual(moving, ET.Element("cylinder", radius=_num(link_width_m / 2), length=_num(abs(d))),
                    xyz=(0, 0, d / 2), color="orange")
        if a != 0:
            _visual(moving, ET.Element("box", size=_triple(abs(a), link_width_m, link_width_m)),
                    xyz=(a / 2, 0, d), color="orange")
        joint = ET.SubElement(robot, "joint", name=f"joint_{k}", type="revolute")
        ET.SubElement(joint, "parent", link=parent_name)
        ET.SubElement(joint, "child", link=f"joint_{k}_link")
        ET.SubElement(joint, "origin", xyz="0 0 0", rpy=_triple(0, 0, theta))
        ET.SubElement(joint, "axis", xyz="0 0 1")
        ET.SubElement(joint, "limit", lower=repr(float(dh.q_min[i])), upper=repr(float(dh.q_max[i])),
                      effort=repr(efforts[i]), velocity=repr(velocities[i]))
        # Tz(d) Tx(a) Rx(alpha): constant, so a fixed joint into DH frame k
        ET.SubElement(robot, "link", name=f"link_{k}")
        fixed = ET.SubElement(robot, "joint", name=f"joint_{k}_dh", type="fixed")
        ET.SubElement(fixed, "parent", link=f"joint_{k}_link")
        ET.SubElement(fixed, "child", link=f"link_{k}")
        ET.SubElement(fixed, "origin", xyz=_triple(a, 0, d), rpy=_triple(alpha, 0, 0))
        parent_name = f"link_{k}"
    ET.SubElement(robot, "link", name="flange")
    flange = ET.SubElement(robot, "joint", name="flange_joint", type="fixed")
    ET.SubElement(flange, "parent", link=parent_name)
    ET.SubElement(flange, "child", link="flange")
    ET.SubElement(flange, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.indent(robot)
    return ET.tostring(robot, encoding="unicode")
