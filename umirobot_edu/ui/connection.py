"""The connection picker: which arm to open (simulated, emulated, a serial port), connect, disconnect.

:func:`available_targets` lists what this computer can open; the picker's
buttons call back into its owner (the control panel), which does the work.
"""
from __future__ import annotations

from typing import Callable

import ipywidgets as widgets

__all__ = ["ConnectionPicker", "available_targets"]


def available_targets() -> list[tuple[str, str]]:
    """``(label, target)`` pairs for ``connect(target)``: the simulated arm, the emulated UNO, the serial ports.

    The emulated UNO is offered only when this computer has what it needs
    (simavr and the AVR toolchain, :func:`umirobot_edu.arms.firmware.emulator.missing_requirements`).
    """
    options = [("Simulated arm", "sim")]
    try:
        from umirobot_edu.arms.firmware.emulator import missing_requirements

        if missing_requirements() is None:
            options.append(("Emulated UNO (simavr)", "emulated"))
    except Exception:  # a check that fails must never break the panel; the simulated arm still works
        pass
    try:
        from umirobot_edu.arms.serial.driver import list_serial_ports

        ports = list_serial_ports()
    except Exception:  # listing ports must never break the panel either
        ports = []
    options += [(f"{p.device} ({p.description})" if p.description else p.device, p.device) for p in ports]
    return options


class ConnectionPicker:
    """A dropdown of :func:`available_targets` with *Rescan ports*, *Connect* and *Disconnect* buttons.

    Parameters
    ----------
    on_connect : callable(target)
        Called with the chosen target when *Connect* is pressed.
    on_disconnect : callable()
        Called when *Disconnect* is pressed.
    """

    def __init__(self, on_connect: Callable[[str], None], on_disconnect: Callable[[], None]) -> None:
        self.source = widgets.Dropdown(options=available_targets(), description="Arm")
        self.rescan_button = widgets.Button(description="Rescan ports", icon="refresh")
        self.connect_button = widgets.Button(description="Connect", button_style="success")
        self.disconnect_button = widgets.Button(description="Disconnect", disabled=True)
        self.rescan_button.on_click(lambda _: self.rescan())
        self.connect_button.on_click(lambda _: on_connect(self.source.value))
        self.disconnect_button.on_click(lambda _: on_disconnect())
        self.widget = widgets.HBox([self.source, self.rescan_button, self.connect_button, self.disconnect_button])

    def rescan(self) -> None:
        """List the targets again (after plugging the arm in); keep the current choice if it is still there."""
        current = self.source.value
        self.source.options = available_targets()
        if current in [value for _, value in self.source.options]:
            self.source.value = current

    def show_connected(self, connected: bool) -> None:
        """Enable *Connect* or *Disconnect*, whichever makes sense now."""
        self.connect_button.disabled = connected
        self.disconnect_button.disabled = not connected
