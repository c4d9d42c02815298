"""Sliders and toggles that play the master device of a board whose inputs are simulated.

Written against the :class:`~umirobot_edu.arms.base.Inputs` capability
(``arm.inputs``): the simulated arm and the emulated UNO have one, a real kit
(whose knobs are real) has none.
"""
from __future__ import annotations

import html

import ipywidgets as widgets

from umirobot_edu.arms.base import Arm, Inputs
from umirobot_edu.arms.firmware.board import ADC_REFERENCE_V, DIGITAL_INPUT_PINS

__all__ = ["SimulatedInputs"]


class SimulatedInputs:
    """Six sliders set the potentiometer voltages (0..5 V), five toggles press the digital inputs.

    Pressed = 0, as with the pull-ups on the board.

    Parameters
    ----------
    arm : Arm
        An arm with settable inputs (``arm.inputs`` is not ``None``): the
        simulated arm, or the emulated UNO (``connect("emulated")``).

    Raises
    ------
    TypeError
        If the arm's inputs cannot be set (a real board).
    """

    def __init__(self, arm: Arm) -> None:
        inputs = getattr(arm, "inputs", None)
        if not isinstance(inputs, Inputs):
            raise TypeError(f"{arm!r} has no simulated inputs (arm.inputs is None: only the simulated and "
                            "emulated arms have them; a real kit's knobs are turned by hand)")
        self.arm, self.inputs = arm, inputs
        state = arm.read()
        self.pot_sliders = [
            widgets.FloatSlider(value=float(v), min=0.0, max=ADC_REFERENCE_V, step=0.01, description=f"A{i} [V]")
            for i, v in enumerate(state.potentiometers)
        ]
        self.button_toggles = [
            widgets.ToggleButton(value=not bool(d), description=f"press D{i}",
                                 tooltip=f"digital input {i} (pin {DIGITAL_INPUT_PINS[i]})")
            for i, d in enumerate(state.digital_inputs)
        ]
        self.error = widgets.HTML()
        for i, s in enumerate(self.pot_sliders):
            s.observe(lambda change, i=i: self._apply(inputs.set_potentiometer, i, float(change["new"])),
                      names="value")
        for i, t in enumerate(self.button_toggles):
            t.observe(lambda change, i=i: self._apply(inputs.set_digital_input, i, 0 if change["new"] else 1),
                      names="value")
        self.widget = widgets.VBox([widgets.HTML("<b>Simulated master device</b>"), *self.pot_sliders,
                                    widgets.HBox(self.button_toggles), self.error])

    def _apply(self, setter, index: int, value) -> None:
        try:
            setter(index, value)
            self.error.value = ""
        except Exception as exc:  # a widget callback has nobody to raise to: show it
            self.error.value = f'<span style="color:#b00">{html.escape(str(exc))}</span>'

    def set_potentiometer(self, index: int, volts: float) -> None:
        """Move potentiometer slider ``index`` (0..5) to ``volts``; the arm sees it after its next loop."""
        if not 0.0 <= float(volts) <= ADC_REFERENCE_V:
            raise ValueError(f"potentiometer voltage must be within [0, {ADC_REFERENCE_V:g}] V, got {volts}")
        self.pot_sliders[index].value = float(volts)

    def press(self, index: int, pressed: bool = True) -> None:
        """Press (``True``) or release digital input ``index`` (0..4)."""
        self.button_toggles[index].value = bool(pressed)
