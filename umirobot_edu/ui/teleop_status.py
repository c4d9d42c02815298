"""A live status line of a teleoperation loop: rate, round trip, last error.

``teleoperation_status(teleop)`` after ``teleop.start()`` (last in a notebook
cell) shows :meth:`umirobot_edu.teleop.loop.Teleoperation.status`, refreshed
while the loop runs; it stops refreshing, showing the final status and any
error, when the loop stops.
"""
from __future__ import annotations

import html
import threading
import time

import ipywidgets as widgets

from umirobot_edu.teleop.loop import Teleoperation

__all__ = ["teleoperation_status"]


def teleoperation_status(teleop: Teleoperation, refresh_s: float = 0.5) -> widgets.HTML:
    """An ``ipywidgets.HTML`` line showing ``teleop.status()``, refreshed every ``refresh_s`` s while it runs.

    Raises
    ------
    TypeError
        If ``teleop`` is not a :class:`~umirobot_edu.teleop.loop.Teleoperation`.
    ValueError
        If ``refresh_s`` is not a positive number of seconds.
    """
    if not isinstance(teleop, Teleoperation):
        raise TypeError(f"teleoperation_status needs a Teleoperation, got {type(teleop).__name__}")
    if not (refresh_s > 0 and refresh_s < float("inf")):
        raise ValueError(f"refresh_s must be a positive number of seconds, got {refresh_s}")
    label = widgets.HTML(html.escape(teleop.status()))
    label.add_class("umirobot-teleop-status")

    def refresh() -> None:
        while True:
            time.sleep(refresh_s)
            label.value = html.escape(teleop.status())
            if not teleop.running:
                return

    threading.Thread(target=refresh, daemon=True, name="Teleoperation status").start()
    return label
