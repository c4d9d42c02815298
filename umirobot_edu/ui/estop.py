"""The emergency stop's widgets: a big red STOP toggle and a keyboard stop box.

Both drive an :class:`~umirobot_edu.teleop.estop.EmergencyStop` latch (the
logic, shared with :class:`~umirobot_edu.teleop.loop.Teleoperation`) and
follow it when something else engages or releases it (a master-device
button, code, the loop), so the button always shows the latch's state.

The keyboard: ipywidgets has no key events for the whole page (that takes the
``ipyevents`` extension, which this course does not install), and a notebook's
keyboard shortcuts cannot reach the kernel. So the stop listens where a
browser does deliver keys to a widget: a text box. Click into the box
*"keyboard stop"* once before you start the arm; from then on any character
key (space, s, ...) typed there engages the stop at once (the box sends every
keystroke, ``continuous_update``). While the box has the focus, JupyterLab's
own single-key shortcuts do not fire, so typing there never edits the
notebook. Releasing is deliberate: the button (or ``panel.release()``), never a key.
"""
from __future__ import annotations

import threading
from typing import Callable

import ipywidgets as widgets

from umirobot_edu.teleop.estop import EmergencyStop

__all__ = ["StopControls", "STOP_LABEL", "STOPPED_LABEL", "KEY_REASON", "BUTTON_REASON"]

#: The toggle's label while released, and while engaged.
STOP_LABEL = "STOP"
STOPPED_LABEL = "STOPPED: click to release"
#: The reasons the latch is given by the widgets.
BUTTON_REASON = "the panel's STOP button"
KEY_REASON = "a key in the panel's keyboard stop box"


class StopControls:
    """The STOP toggle and the keyboard stop box, bound to ``estop``.

    Parameters
    ----------
    estop : EmergencyStop
        The latch the widgets engage and release, and follow.
    on_error : callable(message: str), optional
        Told when a release from the button was refused (the master's stop
        button still pressed); the toggle then goes back to *engaged*.
    """

    def __init__(self, estop: EmergencyStop, on_error: Callable[[str], None] | None = None) -> None:
        if not isinstance(estop, EmergencyStop):
            raise TypeError(f"estop must be an EmergencyStop (umirobot_edu.teleop.estop), got {type(estop).__name__}")
        self.estop = estop
        self._on_error = on_error
        self._syncing = threading.local()  # True while the latch's state is being shown (not a click)
        self.button = widgets.ToggleButton(
            value=estop.engaged, description=STOPPED_LABEL if estop.engaged else STOP_LABEL, button_style="danger",
            icon="stop", tooltip="Emergency stop: hold the arm where it is (click again to release)",
            layout=widgets.Layout(width="20em", height="4em"))
        self.button.style.font_weight = "bold"
        self.button.style.font_size = "1.6em"
        self.button.add_class("umirobot-estop")  # for browser tests
        self.button.observe(self._on_button, names="value")
        self.key_box = widgets.Text(value="", placeholder="click here, then any key stops the arm",
                                    description="keyboard stop", continuous_update=True,
                                    layout=widgets.Layout(width="24em"))
        self.key_box.add_class("umirobot-estop-key")
        self.key_box.observe(self._on_key, names="value")
        self.widget = widgets.HBox([self.button, self.key_box], layout=widgets.Layout(align_items="center"))
        estop.add_listener(on_engage=self._show_engaged, on_release=self._show_released)

    def close(self) -> None:
        """Stop following the latch and remove the widgets."""
        self.estop.remove_listener(on_engage=self._show_engaged, on_release=self._show_released)
        self.widget.close()
        self.button.close()
        self.key_box.close()

    # -- the student's input -----------------------------------------------------------
    def _on_button(self, change) -> None:
        if getattr(self._syncing, "on", False):
            return
        if change["new"]:
            self.estop.engage(BUTTON_REASON)
            self._show(self.estop.engaged)  # also when it was engaged already (no listener call then)
            return
        try:
            self.estop.release()
        except Exception as exc:  # still pressed on the master: the toggle shows the truth again
            self._show(True)
            if self._on_error is not None:
                self._on_error(str(exc))

    def _on_key(self, change) -> None:
        if not change["new"]:
            return  # our own clearing of the box
        self.estop.engage(KEY_REASON)
        self.key_box.value = ""  # ready for the next key

    def press_key(self, key: str = " ") -> None:
        """What a key typed into the keyboard stop box does (for code and tests)."""
        self.key_box.value = str(key) or " "

    # -- the latch's state ---------------------------------------------------------------
    def _show(self, engaged: bool) -> None:
        self._syncing.on = True
        try:
            self.button.value = engaged
            self.button.description = STOPPED_LABEL if engaged else STOP_LABEL
        finally:
            self._syncing.on = False

    def _show_engaged(self, reason: str) -> None:
        self._show(True)

    def _show_released(self) -> None:
        self._show(False)
