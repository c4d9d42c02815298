"""The control panel's status line: connection, status-line rate, last error, emergency stop."""
from __future__ import annotations

import html

__all__ = ["status_line", "status_html"]


def status_line(arm, error: str | None, estop, message: str = "") -> str:
    """The status line as plain text.

    Parameters
    ----------
    arm : Arm or None
        The connected arm (its description, ``line_rate_hz`` and ``last_error``).
    error : str or None
        The panel's own last error, shown when the arm has none.
    estop : EmergencyStop
        Its state and reason lead the line while it is engaged.
    message : str
        The last action's result (e.g. a jog's distance).
    """
    if arm is None:
        parts = ["not connected"]
    else:
        rate = arm.line_rate_hz
        parts = [f"connected: {arm.description}", "line rate: " + ("n/a" if rate is None else f"{rate:.1f} lines/s")]
    shown = (arm.last_error if arm is not None else None) or error
    parts.append(f"last error: {shown or 'none'}")
    if estop.engaged:
        parts.insert(0, f"EMERGENCY STOP: commands frozen ({estop.reason})")
    if message:
        parts.append(message)
    return " | ".join(parts)


def status_html(text: str, alarm: bool) -> str:
    """``text`` escaped, red when ``alarm`` (the emergency stop, a failed connection)."""
    return f'<span style="color:{"#b00" if alarm else "#333"}">{html.escape(text)}</span>'
