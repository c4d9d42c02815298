"""The emergency-stop latch that the teleoperation loop and the control panel share (no widgets).

An :class:`EmergencyStop` is a latch: :meth:`~EmergencyStop.engage` (from the
panel's STOP button, a key, code, or a button of the master device) sets it,
and it stays set until :meth:`~EmergencyStop.release` is called on purpose.
Whoever sends commands asks :attr:`~EmergencyStop.engaged` first:

* :class:`~umirobot_edu.teleop.loop.Teleoperation` sends the follower its
  *reported* pose once (``read().q``: the firmware stops slewing toward the
  old target, docs/robot-facts.md) and then nothing else until released; the
  next target after the release starts from the reported pose again;
* :class:`~umirobot_edu.ui.panel.ControlPanel` does the same with its arm and
  refuses its sliders and jog buttons with
  :class:`~umirobot_edu.ui.panel.EmergencyStopActive`.

A button of the master device can engage it: ``EmergencyStop(digital_input=3)``
and :meth:`~EmergencyStop.watch` on every reading. The digital inputs have
pull-ups (docs/robot-facts.md), so a *pressed* button reads 0 and an
unconnected input reads 1 (never a false stop). The latch does not release
when the button is let go; :meth:`~EmergencyStop.release` refuses while the
last reading still showed it pressed.

Listeners (``on_engage(reason)``, ``on_release()``) are called in the thread
that engaged or released it, e.g. the loop's thread for a master button; a
listener that raises does not keep the latch from engaging (its error is kept
in :attr:`~EmergencyStop.listener_errors`).

>>> stop = EmergencyStop(digital_input=3)
>>> stop.engaged
False
>>> stop.engage("demo")
True
>>> stop.engaged, stop.reason
(True, 'demo')
>>> stop.release(); stop.engaged
False
"""
from __future__ import annotations

import threading
from typing import Callable

import numpy as np

from umirobot_edu.arms.base import ArmState
from umirobot_edu.arms.firmware.board import N_DIGITAL_INPUTS

__all__ = ["EmergencyStop", "EmergencyStopPressed"]

#: How many listener errors are kept (the oldest are dropped).
_MAX_KEPT_ERRORS = 10


class EmergencyStopPressed(RuntimeError):
    """:meth:`EmergencyStop.release` was refused: the stop button of the master device is still pressed."""


class EmergencyStop:
    """A latch: engaged until released on purpose; optionally engaged by a master-device button.

    Parameters
    ----------
    digital_input : int or None
        The digital input (0..4) of the master device that engages the stop
        while it reads 0 (pressed, pull-up); ``None`` (default): no button.
        Choose one your master does not use for anything else
        (:class:`~umirobot_edu.teleop.masters.TaskSpaceMaster` closes the
        gripper with input 0 by default).
    on_engage : callable(reason: str), optional
        Called once each time the latch engages.
    on_release : callable(), optional
        Called once each time it is released.
    """

    def __init__(self, digital_input: int | None = None, on_engage: Callable[[str], None] | None = None,
                 on_release: Callable[[], None] | None = None) -> None:
        if digital_input is not None and (isinstance(digital_input, bool) or not isinstance(digital_input, (int, np.integer))
                                          or not 0 <= digital_input < N_DIGITAL_INPUTS):
            raise ValueError(f"digital_input must be a digital input 0..{N_DIGITAL_INPUTS - 1} of the master device "
                             f"(pressed reads 0) or None for no stop button, got {digital_input!r}")
        self.digital_input = None if digital_input is None else int(digital_input)
        self._lock = threading.RLock()
        self._engaged = False
        self._reason: str | None = None
        self._pressed = False  # the stop button at the last watch()
        self._engage_listeners: list[Callable[[str], None]] = []
        self._release_listeners: list[Callable[[], None]] = []
        #: ``(listener, exception)`` of listeners that raised, the latest last
        self.listener_errors: list[tuple[Callable, BaseException]] = []
        #: how many times the latch has engaged
        self.engage_count = 0
        self.add_listener(on_engage, on_release)

    # -- listeners ---------------------------------------------------------------------
    def add_listener(self, on_engage: Callable[[str], None] | None = None,
                     on_release: Callable[[], None] | None = None) -> None:
        """Call ``on_engage(reason)`` on every engagement and ``on_release()`` on every release."""
        for fn, name in ((on_engage, "on_engage"), (on_release, "on_release")):
            if fn is not None and not callable(fn):
                raise TypeError(f"{name} must be callable, got {fn!r}")
        with self._lock:
            if on_engage is not None:
                self._engage_listeners.append(on_engage)
            if on_release is not None:
                self._release_listeners.append(on_release)

    def remove_listener(self, on_engage=None, on_release=None) -> None:
        """Stop calling listeners added with :meth:`add_listener` (unknown ones are ignored)."""
        with self._lock:
            for fn, listeners in ((on_engage, self._engage_listeners), (on_release, self._release_listeners)):
                if fn in listeners:
                    listeners.remove(fn)

    def _notify(self, listeners, *args) -> None:
        for fn in list(listeners):
            try:
                fn(*args)
            except Exception as exc:  # a broken listener must never keep the stop from engaging
                self.listener_errors.append((fn, exc))
                del self.listener_errors[:-_MAX_KEPT_ERRORS]

    # -- the latch ---------------------------------------------------------------------
    @property
    def engaged(self) -> bool:
        """True from :meth:`engage` until :meth:`release`."""
        return self._engaged

    @property
    def reason(self) -> str | None:
        """Why it engaged (``None`` while released)."""
        return self._reason

    def engage(self, reason: str = "emergency stop") -> bool:
        """Engage the stop (again is harmless); returns True if it was not engaged before.

        The listeners run (in this thread) only when it was not engaged already.
        """
        with self._lock:
            if self._engaged:
                return False
            self._engaged, self._reason = True, str(reason)
            self.engage_count += 1
            # listeners run under the lock: a release() from another thread waits until the hold is sent
            self._notify(self._engage_listeners, self._reason)
        return True

    def release(self) -> None:
        """Release the stop; commands may flow again, starting from the arm's reported pose.

        Raises
        ------
        EmergencyStopPressed
            If the last reading of the master device (:meth:`watch`) showed its
            stop button still pressed; let go of it first.
        """
        with self._lock:
            if self._pressed:
                raise EmergencyStopPressed(
                    f"the stop button (digital input {self.digital_input}) is still pressed: let go of it, "
                    "then release the emergency stop")
            if not self._engaged:
                return
            self._engaged, self._reason = False, None
            self._notify(self._release_listeners)

    def watch(self, state: ArmState) -> bool:
        """Look at one reading of the master device; engage if its stop button is pressed. Returns :attr:`engaged`.

        Without a ``digital_input`` this only returns :attr:`engaged`.
        """
        i = self.digital_input
        if i is None:
            return self._engaged
        pressed = int(state.digital_inputs[i]) == 0  # pull-up: pressed reads 0
        self._pressed = pressed
        if pressed:
            self.engage(f"stop button (digital input {i}) pressed")
        return self._engaged

    def __repr__(self) -> str:
        button = "no stop button" if self.digital_input is None else f"stop button: digital input {self.digital_input}"
        state = f"ENGAGED ({self._reason})" if self._engaged else "released"
        return f"EmergencyStop({state}, {button})"
